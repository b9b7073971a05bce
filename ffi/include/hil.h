/* hil.h: the controller's end of the hil rig for C and C++ (libhil_ffi.so).
 *
 * The State and Signals below are the contract's (`hil contract --json`, docs/contract.md),
 * byte for byte; the static assertions stop a build whose compiler lays them out otherwise. A
 * controller of the quadrotor opens a run, waits for States, answers each requested one with
 * hil_send_command, and closes:
 *
 *     hil_link *l = hil_controller_open(getenv("HIL_RUN_ID"), getenv("HIL_IOX2_PREFIX"),
 *                                       getenv("HIL_IOX2_ROOT"), err, sizeof err);
 *     while (hil_wait_state(l, &s, 1000000000u) >= 0)
 *         if (s.flags & HIL_REQUEST) hil_send_command(l, &s, omega, compute_ns);
 *
 * A controller of a model's run (`hil run --fmu`: Signals both ways, by name) is the same with
 * hil_model_controller_open, hil_wait_signals and hil_send_inputs (below; examples/c/pendulum.c).
 * A link is used from one thread. Build: cc app.c -Iffi/include -Ltarget/debug -lhil_ffi.
 */
#ifndef HIL_H
#define HIL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* State and Signals flags (the contract's `flags`). */
#define HIL_REQUEST     (1u << 0) /* the plant wants this State answered */
#define HIL_END_OF_RUN  (1u << 1) /* the last State: answer it if asked, then stop */
#define HIL_FAILSAFE    (1u << 2) /* the plant is in failsafe */
#define HIL_LOCKSTEP    (1u << 3) /* the run is in lockstep */
#define HIL_DIVERGED    (1u << 4) /* the flight left every physical range */
#define HIL_INVALID     (1u << 5) /* not a measurement (hil_wait_state skips it) */
#define HIL_SATURATED   (1u << 8) /* RotorCommand: a speed was clamped */
#define HIL_STALE_INPUT (1u << 9) /* RotorCommand: computed from an old State */

/* Error codes (negative returns). */
#define HIL_ERR_ARGUMENT (-1)
#define HIL_ERR_IPC      (-2)
#define HIL_ERR_PANIC    (-3)

/* The State, as the plant publishes it every step (`hil::State/v1`, 176 bytes, alignment 8). */
typedef struct hil_state {
    uint64_t seq;        /* publication counter of the plant's session, from 0 */
    uint64_t session;    /* the plant's process instance */
    uint64_t step;       /* plant step k (t = k / plant rate) */
    double sim_time;     /* simulated time, s */
    uint64_t publish_ns; /* CLOCK_MONOTONIC at publication, ns */
    uint32_t flags;      /* HIL_* flags */
    uint32_t _reserved;
    double x[12];        /* x y z (m), vx vy vz (m/s), phi theta psi (rad), their rates (rad/s) */
    double omega[4];     /* rotor speeds acting on the body, rad/s */
} hil_state;

#if defined(__cplusplus)
static_assert(sizeof(hil_state) == 176, "hil_state must be the contract's 176 bytes");
static_assert(alignof(hil_state) == 8, "hil_state must be aligned to 8");
static_assert(offsetof(hil_state, flags) == 40, "hil_state.flags at 40");
static_assert(offsetof(hil_state, x) == 48, "hil_state.x at 48");
static_assert(offsetof(hil_state, omega) == 144, "hil_state.omega at 144");
#else
_Static_assert(sizeof(hil_state) == 176, "hil_state must be the contract's 176 bytes");
_Static_assert(_Alignof(hil_state) == 8, "hil_state must be aligned to 8");
_Static_assert(offsetof(hil_state, sim_time) == 24, "hil_state.sim_time at 24");
_Static_assert(offsetof(hil_state, flags) == 40, "hil_state.flags at 40");
_Static_assert(offsetof(hil_state, x) == 48, "hil_state.x at 48");
_Static_assert(offsetof(hil_state, omega) == 144, "hil_state.omega at 144");
#endif

/* The most values a Signals holds. */
#define HIL_MAX_SIGNALS 48

/* Signals (`hil::Signals/v1`, 472 bytes, alignment 8): a model's outputs, published by its plant
 * every step on hil/<run>/signals, and its inputs, the controller's answer on hil/<run>/inputs.
 * values[i] is the i-th name of the run (HIL_MODEL_OUTPUTS, resp. HIL_MODEL_INPUTS; by name:
 * hil_signal_index, hil_input_index); values[count..] are 0. */
typedef struct hil_signals {
    uint64_t seq;               /* publication counter of the publisher's session, from 0 */
    uint64_t session;           /* the publishing process instance */
    uint64_t step;              /* plant step k; an answer: the step of the Signals answered */
    double sim_time;            /* simulated time, s; an answer: that of the Signals answered */
    uint64_t publish_ns;        /* CLOCK_MONOTONIC at publication, ns */
    uint32_t flags;             /* HIL_* flags */
    uint32_t count;             /* how many of values are used */
    uint64_t layout;            /* FNV-1a 64 of "outputs,...;inputs,...": the same both ways */
    uint64_t answer_seq;        /* an answer: seq of the Signals answered (0 from the plant) */
    uint64_t answer_session;    /* an answer: its session */
    uint64_t answer_publish_ns; /* an answer: its publish_ns */
    uint64_t compute_ns;        /* an answer: Signals read -> answer written, ns */
    double values[HIL_MAX_SIGNALS];
} hil_signals;

#if defined(__cplusplus)
static_assert(sizeof(hil_signals) == 472, "hil_signals must be the contract's 472 bytes");
static_assert(alignof(hil_signals) == 8, "hil_signals must be aligned to 8");
static_assert(offsetof(hil_signals, sim_time) == 24, "hil_signals.sim_time at 24");
static_assert(offsetof(hil_signals, flags) == 40, "hil_signals.flags at 40");
static_assert(offsetof(hil_signals, count) == 44, "hil_signals.count at 44");
static_assert(offsetof(hil_signals, layout) == 48, "hil_signals.layout at 48");
static_assert(offsetof(hil_signals, answer_seq) == 56, "hil_signals.answer_seq at 56");
static_assert(offsetof(hil_signals, answer_session) == 64, "hil_signals.answer_session at 64");
static_assert(offsetof(hil_signals, answer_publish_ns) == 72,
              "hil_signals.answer_publish_ns at 72");
static_assert(offsetof(hil_signals, compute_ns) == 80, "hil_signals.compute_ns at 80");
static_assert(offsetof(hil_signals, values) == 88, "hil_signals.values at 88");
#else
_Static_assert(sizeof(hil_signals) == 472, "hil_signals must be the contract's 472 bytes");
_Static_assert(_Alignof(hil_signals) == 8, "hil_signals must be aligned to 8");
_Static_assert(offsetof(hil_signals, sim_time) == 24, "hil_signals.sim_time at 24");
_Static_assert(offsetof(hil_signals, flags) == 40, "hil_signals.flags at 40");
_Static_assert(offsetof(hil_signals, count) == 44, "hil_signals.count at 44");
_Static_assert(offsetof(hil_signals, layout) == 48, "hil_signals.layout at 48");
_Static_assert(offsetof(hil_signals, answer_seq) == 56, "hil_signals.answer_seq at 56");
_Static_assert(offsetof(hil_signals, answer_session) == 64, "hil_signals.answer_session at 64");
_Static_assert(offsetof(hil_signals, answer_publish_ns) == 72,
               "hil_signals.answer_publish_ns at 72");
_Static_assert(offsetof(hil_signals, compute_ns) == 80, "hil_signals.compute_ns at 80");
_Static_assert(offsetof(hil_signals, values) == 88, "hil_signals.values at 88");
#endif

typedef struct hil_link hil_link;

/* Joins the run `run_id` (NULL: "default") in the iceoryx2 domain `iox2_prefix` (NULL:
 * "iox2_") and folder `iox2_root` (NULL or "": iceoryx2's default) as its controller. NULL on
 * failure, with the reason in `err` (NUL-terminated, at most err_len bytes). HIL_SYNC and
 * HIL_WAIT in the environment say how hil_wait_state waits (below). */
hil_link *hil_controller_open(const char *run_id, const char *iox2_prefix,
                              const char *iox2_root, char *err, size_t err_len);

/* Waits up to timeout_ns for the next State to answer: 1 got one (in *out), 0 timed out, < 0
 * an error (hil_last_error). HIL_SYNC=lockstep (or unset) at open: every State in order; free
 * or triggered: the newest one waiting. Invalid, replayed and out-of-range States are skipped
 * (the broken ones counted: hil_rejected).
 * HIL_WAIT=spin: polls without sleeping; else it sleeps on the plant's event (free: polls every
 * 100 us, as the plant wakes nobody then). */
int hil_wait_state(hil_link *link, hil_state *out, uint64_t timeout_ns);

/* Publishes the RotorCommand answering `answered` with the rotor speeds omega (rad/s, finite,
 * in [0, 1e4]: the plant refuses and counts anything else) and the compute time, and wakes the
 * plant: 0 ok, < 0 an error. */
int hil_send_command(hil_link *link, const hil_state *answered, const double omega[4],
                     uint64_t compute_ns);

/* A model's run (`hil run --fmu`, Signals both ways). The same waits, errors, hil_last_error,
 * hil_now_ns and hil_close as the quadrotor's link; hil_wait_state and hil_send_command on a
 * model's link (and these on the quadrotor's) fail with HIL_ERR_ARGUMENT. */

/* Joins the model's run `run_id` as its controller (domain as hil_controller_open): it takes the
 * outputs on hil/<run>/signals and answers with the inputs on hil/<run>/inputs. `outputs` and
 * `inputs` are the run's names, comma-separated, in message order (NULL: the environment's
 * HIL_MODEL_OUTPUTS, HIL_MODEL_INPUTS, which `hil run --fmu` sets). NULL on failure (names unset,
 * empty, repeated or more than HIL_MAX_SIGNALS; the domain), with the reason in `err`. */
hil_link *hil_model_controller_open(const char *run_id, const char *iox2_prefix,
                                    const char *iox2_root, const char *outputs,
                                    const char *inputs, char *err, size_t err_len);

/* The index of output `name` in a received hil_signals' values (resp. of input `name` in what
 * hil_send_inputs takes), -1 if the run has none of that name (or the link is not a model's). */
int hil_signal_index(const hil_link *link, const char *name);
int hil_input_index(const hil_link *link, const char *name);

/* How many outputs (resp. inputs) the run has; -1 if the link is not a model's. */
int hil_signal_count(const hil_link *link);
int hil_input_count(const hil_link *link);

/* Waits up to timeout_ns for the next Signals to answer, as hil_wait_state: 1 got one (in
 * *out), 0 timed out, < 0 an error. Signals of other names (another layout hash), another count,
 * a value or sim_time not finite, or a negative sim_time are refused and counted (hil_rejected:
 * how many, and why the last); invalid, replayed and older ones are skipped. */
int hil_wait_signals(hil_link *link, hil_signals *out, uint64_t timeout_ns);

/* Publishes the Signals answering `answered` with the model's inputs[0..count] (in the run's
 * order; count must be hil_input_count) and the compute time, and wakes the plant: answer_seq,
 * answer_session, answer_publish_ns echo `answered`, step and sim_time are its, layout and count
 * the link's. 0 ok; HIL_ERR_ARGUMENT, nothing sent, if count is not the run's or an input is not
 * finite (hil_last_error names it); < 0 another error. */
int hil_send_inputs(hil_link *link, const hil_signals *answered, const double *inputs,
                    size_t count, uint64_t compute_ns);

/* How many received States or Signals the link refused as broken since it opened, and the reason
 * of the last (into `why`, NUL-terminated, at most why_len bytes; "" if none; NULL: not asked). */
uint64_t hil_rejected(const hil_link *link, char *why, size_t why_len);

/* The last error of the link ("" if none), valid until the next call on it. */
const char *hil_last_error(hil_link *link);

/* CLOCK_MONOTONIC, ns: the rig's clock (for compute_ns). */
uint64_t hil_now_ns(void);

/* Leaves the run and frees the link, of either kind; NULL is ignored. */
void hil_close(hil_link *link);

#ifdef __cplusplus
}
#endif

#endif /* HIL_H */
