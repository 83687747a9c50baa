//! Round trips over the real iceoryx2 link, plant and controller ends in two threads.

use std::time::Duration;

use shm_schema::{ControlCommand, Header, PlantState, ServiceNames};
use shm_transport::clock::now_ns;
use shm_transport::{ControllerLink, PlantLink, Received, WaitStrategy};

fn run_id(tag: &str) -> String {
    format!("t-{tag}-{}", std::process::id())
}

fn ping_pong(wait: WaitStrategy, steps: u64) -> u64 {
    shm_transport::quiet_iceoryx2_logs();
    let id = run_id(wait.as_str());
    let tag = ServiceNames::run_tag(&id);
    let id2 = id.clone();
    let ctrl = std::thread::spawn(move || {
        let mut link = ControllerLink::open_controller(&id2, wait).expect("controller link");
        link.wait_for_peer(Duration::from_secs(5))
            .expect("plant connects");
        let mut last = None;
        let mut skipped = 0;
        let mut answered = 0u64;
        loop {
            match link
                .receive_state(last, now_ns() + 200_000_000, &mut skipped)
                .expect("receive")
            {
                Received::Sample(s) => {
                    last = Some(s.header.step);
                    let mut c = ControlCommand {
                        header: s.header,
                        ..ControlCommand::default()
                    };
                    c.motor_torque_nm = s.vehicle_speed_mps * 2.0;
                    link.send(c).expect("send");
                    answered += 1;
                }
                Received::Timeout => {
                    if link.peer_gone() {
                        return answered;
                    }
                }
                Received::Interrupted => return answered,
            }
        }
    });
    let mut link = PlantLink::open_plant(&id, wait).expect("plant link");
    link.wait_for_peer(Duration::from_secs(5))
        .expect("controller connects");
    let mut stale = 0;
    for k in 0..steps {
        let s = PlantState {
            header: Header::new(k, tag),
            vehicle_speed_mps: k as f64,
            ..PlantState::default()
        };
        link.send(s).expect("send");
        match link
            .receive_command(k, now_ns() + 1_000_000_000, &mut stale)
            .expect("receive")
        {
            Received::Sample(c) => {
                assert_eq!(c.header.step, k, "answer matches the step");
                assert_eq!(c.motor_torque_nm, k as f64 * 2.0);
            }
            other => panic!("no answer for step {k}: {other:?}"),
        }
    }
    drop(link);
    let answered = ctrl.join().expect("controller thread");
    assert_eq!(stale, 0);
    answered
}

#[test]
fn yield_hand_off_answers_every_step_in_order() {
    assert_eq!(ping_pong(WaitStrategy::Yield, 20_000), 20_000);
}

#[test]
fn event_wake_ups_answer_every_step_in_order() {
    assert_eq!(ping_pong(WaitStrategy::Event, 2_000), 2_000);
}

#[test]
fn a_second_controller_publisher_on_a_run_is_refused() {
    shm_transport::quiet_iceoryx2_logs();
    let id = run_id("dup");
    let _plant = PlantLink::open_plant(&id, WaitStrategy::Yield).expect("plant");
    let _first = ControllerLink::open_controller(&id, WaitStrategy::Yield).expect("first");
    let second = ControllerLink::open_controller(&id, WaitStrategy::Yield);
    assert!(second.is_err(), "second publisher must be refused");
}
