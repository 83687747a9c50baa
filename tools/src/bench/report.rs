//! The bench's report: the goals marked met or not, the terminal table, the default
//! output folder's time stamp.

use std::time::SystemTime;

use serde_json::{json, Map, Value};

/// The goals, each as met / not met / null when a part did not run. Reported, never
/// asserted.
pub fn goals(report: &Map<String, Value>) -> Value {
    let num = |part: &str, key: &str| {
        report
            .get(part)
            .and_then(|p| p.get(key))
            .and_then(Value::as_f64)
    };
    let cmp = |v: Option<bool>| v.map(Value::Bool).unwrap_or(Value::Null);
    json!({
        "lockstep_ratio_max": LOCKSTEP_RATIO_GOAL,
        "lockstep_within_ratio": cmp(num("lockstep", "ratio_to_limit").map(|r| r <= LOCKSTEP_RATIO_GOAL)),
        "overruns_within_timer_baseline": cmp(
            num("realtime", "overruns").zip(num("host", "timer_late_over_period")).map(|(o, t)| o <= t)
        ),
        "turnaround_p99_max_us": TURNAROUND_P99_GOAL_US,
        "turnaround_p99_within": cmp(num("realtime", "turnaround_p99_us").map(|t| t < TURNAROUND_P99_GOAL_US)),
    })
}

/// Goal: lockstep per-step time within this factor of (RTT p50 + step p50).
const LOCKSTEP_RATIO_GOAL: f64 = 1.3;
/// Goal: real-time turnaround p99 below this, us.
const TURNAROUND_P99_GOAL_US: f64 = 100.0;

pub fn render_table(report: &Map<String, Value>) -> String {
    let mut s = String::new();
    let rows: [(&str, &[&str], &str); 13] = [
        ("host", &["timer", "late"], "host timer lateness"),
        (
            "host",
            &["timer", "sleep_overshoot"],
            "host nanosleep overshoot",
        ),
        ("ipc_limit", &["rtt"], "ipc-limit RTT"),
        ("ipc_limit", &["event_rtt"], "ipc-limit RTT (event wait)"),
        ("step_cost", &["step"], "step-cost plant+controller"),
        ("step_cost", &["plant"], "step-cost plant"),
        ("step_cost", &["controller"], "step-cost controller"),
        ("lockstep", &["turnaround"], "lockstep turnaround"),
        ("lockstep", &["plant_step"], "lockstep plant step"),
        ("realtime", &["tick_lateness"], "realtime tick lateness"),
        ("realtime", &["turnaround"], "realtime turnaround"),
        ("realtime", &["plant_step"], "realtime plant step"),
        (
            "realtime",
            &["command_delivery"],
            "realtime command delivery",
        ),
    ];
    s.push_str(&format!(
        "{:<28} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
        "figure (us)", "count", "p50", "p99", "p99.9", "p99.99", "max"
    ));
    for (part, path, label) in rows {
        let Some(mut v) = report.get(part) else {
            continue;
        };
        let mut found = true;
        for k in path {
            match v.get(*k) {
                Some(x) => v = x,
                None => found = false,
            }
        }
        if !found {
            continue;
        }
        let f = |k: &str| v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
        s.push_str(&format!(
            "{:<28} {:>9} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2}\n",
            label,
            f("count"),
            f("p50_us"),
            f("p99_us"),
            f("p99_9_us"),
            f("p99_99_us"),
            f("max_us")
        ));
    }
    let get = |part: &str, key: &str| report.get(part).and_then(|p| p.get(key)).cloned();
    let show = |v: Option<Value>| match v {
        Some(Value::Number(n)) => match n.as_f64() {
            Some(x) if n.is_f64() => format!("{x:.3}"),
            _ => n.to_string(),
        },
        Some(Value::Null) | None => "n/a".into(),
        Some(Value::String(t)) => t,
        Some(v) => v.to_string(),
    };
    if let Some(h) = report.get("host") {
        s.push_str(&format!(
            "host: {} cores, kernel {}, {}, sched_rt_runtime_us {}, timer slack {} ns; timer wake-ups > 1 period late: {}\n",
            show(h.get("cores").cloned()),
            h.get("kernel").and_then(Value::as_str).unwrap_or("?"),
            h.get("preemption").and_then(Value::as_str).unwrap_or("?"),
            show(h.get("sched_rt_runtime_us").cloned()),
            show(h.get("timer_slack_ns").cloned()),
            show(h.get("timer_late_over_period").cloned()),
        ));
    }
    let steal: Vec<String> = ["host", "ipc_limit", "step_cost", "lockstep", "realtime"]
        .iter()
        .filter_map(|p| {
            let v = report.get(*p)?.get("steal_pct")?.as_f64()?;
            Some(format!("{p} {v:.1}%"))
        })
        .collect();
    if !steal.is_empty() {
        s.push_str(&format!(
            "CPU time stolen by the hypervisor during each part: {}\n",
            steal.join(", ")
        ));
    }
    if report.contains_key("ipc_limit") {
        s.push_str(&format!(
            "ipc-limit: wait {}, {} round trips/s\n",
            show(get("ipc_limit", "wait")),
            show(get("ipc_limit", "round_trips_per_s"))
        ));
    }
    if report.contains_key("lockstep") {
        s.push_str(&format!(
            "lockstep: {} steps in {} s = {} steps/s; {} us/step against limit {} us (RTT p50 + step p50): ratio {} (goal <= 1.3); medians only {}\n",
            show(get("lockstep", "steps")),
            show(get("lockstep", "wall_s")),
            show(get("lockstep", "steps_per_s")),
            show(get("lockstep", "per_step_us")),
            show(get("lockstep", "limit_per_step_us")),
            show(get("lockstep", "ratio_to_limit")),
            show(get("lockstep", "ratio_of_medians")),
        ));
    }
    if report.contains_key("realtime") {
        s.push_str(&format!(
            "realtime: {} steps in {} s = {} Hz; late commands {}, overruns {} ({}), longest overrun run {}; goals: overruns <= timer late-over-period {}, turnaround p99 {} us < 100\n",
            show(get("realtime", "steps")),
            show(get("realtime", "wall_s")),
            show(get("realtime", "loop_rate_hz")),
            show(get("realtime", "late_commands")),
            show(get("realtime", "overruns")),
            get("realtime", "overruns_source").and_then(|v| v.as_str().map(String::from)).unwrap_or_default(),
            show(get("realtime", "longest_overrun_run")),
            show(get("host", "timer_late_over_period")),
            show(get("realtime", "turnaround_p99_us")),
        ));
    }
    s
}

/// `YYYYmmdd-HHMMSS` in UTC.
pub fn utc_stamp(t: SystemTime) -> String {
    let secs = t
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn utc_stamp_formats_the_civil_date() {
        let t = SystemTime::UNIX_EPOCH + Duration::from_secs(1_781_308_800 + 3_723);
        assert_eq!(utc_stamp(t), "20260613-010203");
        let leap = SystemTime::UNIX_EPOCH + Duration::from_secs(1_709_164_800);
        assert_eq!(utc_stamp(leap), "20240229-000000");
    }
}
