/* A controller in C against the generated wire header (hil_wire.h).
 *
 * Without iceoryx2's C bindings this builds a self-check: it prints the run's service names
 * and answers one state the way the loop would (`cc -I tools/c tools/c/simple_controller.c`).
 * With them (-DHIL_WITH_ICEORYX2 and iceoryx2's C include and library paths, see README.md
 * "Bring your own controller") it closes the loop of a `hil run --controller external` run.
 *
 * Control law, per 1 ms step: motor torque = accelerator pedal x the motor's present motoring
 * limit (the plant reports it); friction brake = brake pedal x the full-brake wheel torque;
 * line pressure at Pmax (zero solenoid current: the solenoid is normal-high); the elements of
 * the one gear it drives in held at Pmax; engine off; electric oil pump off. The gear, its
 * elements, Pmax and the full-brake torque are arguments (take them from
 * controller/calibration/line_pressure.toml and controller.toml), not constants here. */

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hil_wire.h"

/* What the law needs from the calibration. */
typedef struct hil_simple_params {
    int32_t gear;
    uint32_t slot_mask; /* bit i: element slot i is applied in that gear */
    double p_max_pa;
    double full_brake_wheel_torque_nm;
} hil_simple_params;

/* Not one of the built-in line-pressure strategies. */
#define SIMPLE_STRATEGY 0xffffffffu

static void hil_simple_control(const hil_simple_params *p, const hil_PlantState *s, uint32_t run_tag,
                               hil_ControlCommand *c) {
    memset(c, 0, sizeof *c);
    c->header.schema_version = HIL_SCHEMA_VERSION;
    c->header.run_tag = run_tag;
    c->header.step = s->header.step; /* the answer carries the step it answers */
    c->header.sim_time_s = s->header.sim_time_s;
    c->motor_torque_nm = s->accel_pedal * s->motor_max_torque_nm;
    c->friction_brake_torque_nm = s->brake_pedal * p->full_brake_wheel_torque_nm;
    c->lcsv_current_a = 0.0;
    c->line_pressure_target_pa = p->p_max_pa;
    for (unsigned i = 0; i < HIL_MAX_ELEMENTS; ++i) {
        c->element_pressure_pa[i] = (p->slot_mask >> i & 1u) ? p->p_max_pa : 0.0;
    }
    c->input_torque_est_nm = c->motor_torque_nm;
    c->gear_cmd = p->gear;
    c->engine_run = 0;
    c->hpcu_mode = HIL_HPCU_MODE_EV;
    c->strategy = SIMPLE_STRATEGY;
}

#ifdef HIL_WITH_ICEORYX2
int hil_simple_loop(const char *run_id, const hil_simple_params *p);
#endif

static int usage(const char *argv0) {
    fprintf(stderr,
            "usage: %s RUN_ID GEAR SLOT_MASK PMAX_PA FULL_BRAKE_WHEEL_TORQUE_NM\n"
            "  e.g. %s demo 1 0x3 1.6e6 4875 (gear 1 applies slots 0 and 1; Pmax 16 bar)\n",
            argv0, argv0);
    return 2;
}

int main(int argc, char **argv) {
    if (argc != 6) {
        return usage(argv[0]);
    }
    const char *run_id = argv[1];
    hil_simple_params p = {
        .gear = (int32_t)strtol(argv[2], NULL, 10),
        .slot_mask = (uint32_t)strtoul(argv[3], NULL, 0),
        .p_max_pa = strtod(argv[4], NULL),
        .full_brake_wheel_torque_nm = strtod(argv[5], NULL),
    };
    char name[256];
    if (hil_service_name(name, sizeof name, run_id, HIL_SERVICE_STATE) >= (int)sizeof name) {
        fprintf(stderr, "run id '%s' too long (at most %u bytes)\n", run_id, (unsigned)HIL_RUN_ID_MAX_LEN);
        return 2;
    }
    printf("state service %s (%s, %zu bytes), run tag %#010x\n", name, HIL_PLANT_STATE_TYPE_NAME,
           sizeof(hil_PlantState), (unsigned)hil_run_tag(run_id));
#ifdef HIL_WITH_ICEORYX2
    return hil_simple_loop(run_id, &p);
#else
    hil_PlantState s;
    hil_ControlCommand c;
    memset(&s, 0, sizeof s);
    s.header.step = 7;
    s.accel_pedal = 0.5;
    s.motor_max_torque_nm = 200.0;
    hil_simple_control(&p, &s, hil_run_tag(run_id), &c);
    printf("answer to step %llu: motor %.1f N m, gear %d, line pressure target %.0f Pa\n",
           (unsigned long long)c.header.step, c.motor_torque_nm, (int)c.gear_cmd, c.line_pressure_target_pa);
    return 0;
#endif
}

#ifdef HIL_WITH_ICEORYX2
#include <stdalign.h>

#include "iox2/iceoryx2.h"

/* The loop over iceoryx2's C API: state subscriber and command publisher on the run's services,
 * polled (no event services, so start the run with `--wait yield`, the lockstep default).
 * The node is built with iceoryx2's default configuration search, which reads
 * $PWD/config/iceoryx2.toml first: start this program in the run directory, where the plant
 * wrote that file with the run's root path and prefix. */
int hil_simple_loop(const char *run_id, const hil_simple_params *p) {
    char state_name[256], command_name[256];
    hil_service_name(state_name, sizeof state_name, run_id, HIL_SERVICE_STATE);
    hil_service_name(command_name, sizeof command_name, run_id, HIL_SERVICE_COMMAND);
    const uint32_t tag = hil_run_tag(run_id);

    iox2_node_builder_h node_builder = iox2_node_builder_new(NULL);
    iox2_node_h node = NULL;
    if (iox2_node_builder_create(node_builder, NULL, iox2_service_type_e_IPC, &node) != IOX2_OK) {
        fprintf(stderr, "cannot create the iceoryx2 node\n");
        return 1;
    }
    iox2_port_factory_pub_sub_h services[2] = {NULL, NULL};
    const char *names[2] = {state_name, command_name};
    const char *types[2] = {HIL_PLANT_STATE_TYPE_NAME, HIL_CONTROL_COMMAND_TYPE_NAME};
    const size_t sizes[2] = {sizeof(hil_PlantState), sizeof(hil_ControlCommand)};
    const size_t aligns[2] = {alignof(hil_PlantState), alignof(hil_ControlCommand)};
    const uint64_t max_subscribers[2] = {2, 1};
    for (int i = 0; i < 2; ++i) {
        iox2_service_name_h sn = NULL;
        if (iox2_service_name_new(NULL, names[i], strlen(names[i]), &sn) != IOX2_OK) {
            fprintf(stderr, "bad service name %s\n", names[i]);
            return 2;
        }
        iox2_service_builder_h sb = iox2_node_service_builder(&node, NULL, iox2_cast_service_name_ptr(sn));
        iox2_service_builder_pub_sub_h ps = iox2_service_builder_pub_sub(sb);
        iox2_service_builder_pub_sub_set_payload_type_details(&ps, iox2_type_variant_e_FIXED_SIZE, types[i],
                                                              strlen(types[i]), sizes[i], aligns[i]);
        iox2_service_builder_pub_sub_set_max_publishers(&ps, 1);
        iox2_service_builder_pub_sub_set_max_subscribers(&ps, max_subscribers[i]);
        iox2_service_builder_pub_sub_set_subscriber_max_buffer_size(&ps, 4);
        iox2_service_builder_pub_sub_set_history_size(&ps, 0);
        iox2_service_builder_pub_sub_set_enable_safe_overflow(&ps, true);
        if (iox2_service_builder_pub_sub_open_or_create(ps, NULL, &services[i]) != IOX2_OK) {
            fprintf(stderr, "cannot open %s (is the run up, with the same iceoryx2 root and prefix?)\n",
                    names[i]);
            return 1;
        }
    }
    iox2_subscriber_h sub = NULL;
    iox2_publisher_h pub = NULL;
    iox2_port_factory_subscriber_builder_h subb = iox2_port_factory_pub_sub_subscriber_builder(&services[0], NULL);
    iox2_port_factory_publisher_builder_h pubb = iox2_port_factory_pub_sub_publisher_builder(&services[1], NULL);
    if (iox2_port_factory_subscriber_builder_create(subb, NULL, &sub) != IOX2_OK
        || iox2_port_factory_publisher_builder_create(pubb, NULL, &pub) != IOX2_OK) {
        fprintf(stderr, "cannot create the ports (another controller attached?)\n");
        return 1;
    }
    uint64_t answered = 0;
    for (;;) {
        iox2_sample_h sample = NULL;
        if (iox2_subscriber_receive(&sub, NULL, &sample) != IOX2_OK) {
            break;
        }
        if (sample == NULL) {
            continue; /* poll; a production client would yield or wait on the state event */
        }
        const hil_PlantState *s = NULL;
        iox2_sample_payload(&sample, (const void **)&s, NULL);
        hil_ControlCommand c;
        hil_simple_control(p, s, tag, &c);
        iox2_sample_drop(sample);
        iox2_sample_mut_h out = NULL;
        if (iox2_publisher_loan_slice_uninit(&pub, NULL, &out, 1) != IOX2_OK) {
            break;
        }
        void *payload = NULL;
        iox2_sample_mut_payload_mut(&out, &payload, NULL);
        memcpy(payload, &c, sizeof c);
        if (iox2_sample_mut_send(out, NULL) != IOX2_OK) {
            break;
        }
        ++answered;
    }
    fprintf(stderr, "answered %llu states\n", (unsigned long long)answered);
    iox2_publisher_drop(pub);
    iox2_subscriber_drop(sub);
    iox2_port_factory_pub_sub_drop(services[1]);
    iox2_port_factory_pub_sub_drop(services[0]);
    iox2_node_drop(node);
    return 0;
}
#endif
