/* hil.h: the controller's end of the hil rig for C and C++ (libhil_ffi.so).
 *
 * The State below is the contract's (`hil contract --json`, docs/contract.md), byte for byte;
 * the static assertions stop a build whose compiler lays it out otherwise. A controller opens a
 * run, waits for States, answers each requested one with hil_send_command, and closes:
 *
 *     hil_link *l = hil_controller_open(getenv("HIL_RUN_ID"), getenv("HIL_IOX2_PREFIX"),
 *                                       getenv("HIL_IOX2_ROOT"), err, sizeof err);
 *     while (hil_wait_state(l, &s, 1000000000u) >= 0)
 *         if (s.flags & HIL_REQUEST) hil_send_command(l, &s, omega, compute_ns);
 *
 * A link is used from one thread. Build: cc app.c -Iffi/include -Ltarget/debug -lhil_ffi.
 */
#ifndef HIL_H
#define HIL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* State flags (the contract's `flags`). */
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

typedef struct hil_link hil_link;

/* Joins the run `run_id` (NULL: "default") in the iceoryx2 domain `iox2_prefix` (NULL:
 * "iox2_") and folder `iox2_root` (NULL or "": iceoryx2's default) as its controller. NULL on
 * failure, with the reason in `err` (NUL-terminated, at most err_len bytes). HIL_SYNC and
 * HIL_WAIT in the environment say how hil_wait_state waits (below). */
hil_link *hil_controller_open(const char *run_id, const char *iox2_prefix,
                              const char *iox2_root, char *err, size_t err_len);

/* Waits up to timeout_ns for the next State to answer: 1 got one (in *out), 0 timed out, < 0
 * an error (hil_last_error). HIL_SYNC=lockstep (or unset) at open: every State in order; free
 * or triggered: the newest one waiting. Invalid, replayed and out-of-range States are skipped.
 * HIL_WAIT=spin: polls without sleeping; else it sleeps on the plant's event (free: polls every
 * 100 us, as the plant wakes nobody then). */
int hil_wait_state(hil_link *link, hil_state *out, uint64_t timeout_ns);

/* Publishes the RotorCommand answering `answered` with the rotor speeds omega (rad/s, finite,
 * in [0, 1e4]: the plant refuses and counts anything else) and the compute time, and wakes the
 * plant: 0 ok, < 0 an error. */
int hil_send_command(hil_link *link, const hil_state *answered, const double omega[4],
                     uint64_t compute_ns);

/* The last error of the link ("" if none), valid until the next call on it. */
const char *hil_last_error(hil_link *link);

/* CLOCK_MONOTONIC, ns: the rig's clock (for compute_ns). */
uint64_t hil_now_ns(void);

/* Leaves the run and frees the link; NULL is ignored. */
void hil_close(hil_link *link);

#ifdef __cplusplus
}
#endif

#endif /* HIL_H */
