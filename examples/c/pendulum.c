/* pendulum.c: a controller of a model's run in C, through libhil_ffi.so and hil.h.
 *
 * The damped pendulum of examples/fmu/pendulum.py (an FMU built by PythonFMU) balanced upright
 * (its unstable equilibrium, started near it with --param theta0=2.84) by an LQR: the law of examples/fmu/pendulum-lqr (Rust) and pendulum_lqr.py
 * (Python), reading the outputs `theta` and `omega` and writing the input `u` by name.
 *
 *   cc examples/c/pendulum.c -Iffi/include -Ltarget/debug -lhil_ffi -Wl,-rpath,$PWD/target/debug -lm -o pendulum
 *   hil run --fmu Pendulum.fmu --fmu-preload "$LIBPYTHON" --sync lockstep --param theta0=2.84 --controller-cmd ./pendulum
 *   ./pendulum --gains      # prints K and exits
 *
 * theta is the angle from hanging down (rad), omega its rate, u the torque at the pivot (N m):
 * m l^2 omega' = u - b omega - m g l sin(theta). The law holds THETA_REF by the torque that
 * balances gravity there plus the continuous LQR of the linearization at THETA_REF:
 *
 *   u = m g l sin(THETA_REF) - K [theta - THETA_REF, omega]
 *   A = [[0, 1], [-(g/l) cos(THETA_REF), -b/(m l^2)]],  B = [0, 1/(m l^2)]
 *   Q = diag(100, 1),  R = 1
 *
 * K is solved at start in closed form (lqr_gain). The run comes from the environment `hil run`
 * sets (HIL_RUN_ID, HIL_IOX2_PREFIX, HIL_IOX2_ROOT, HIL_SYNC, HIL_WAIT, HIL_PEER_TIMEOUT,
 * HIL_DURATION, HIL_PLANT_RATE; the names HIL_MODEL_OUTPUTS, HIL_MODEL_INPUTS: docs/contract.md).
 * Lockstep: every requested Signals answered in order; free: the newest one, once (hil.h's
 * hil_wait_signals does either, as HIL_SYNC says). Exit 0 at the end of the run, 1 on an error. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hil.h"

/* The pendulum FMU's default parameters (examples/fmu/pendulum.py). */
static const double M = 1.0, L = 0.5, G = 9.81, B = 0.1;
/* The LQR's weights. */
static const double Q1 = 100.0, Q2 = 1.0, R = 1.0;
/* Where the pendulum is held: upright (pi from hanging down), its unstable equilibrium. */
#define THETA_REF 3.14159265358979323846

/* The positive root of s x^2 - 2 a x - c = 0 (s > 0, c > 0), without cancellation. */
static double positive_root(double s, double a, double c) {
    double d = sqrt(a * a + s * c);
    return a > 0.0 ? (a + d) / s : c / (d - a);
}

/* The continuous LQR gain of x' = A x + B u, A = [[0, 1], [a1, a2]], B = [0, bb], Q = diag(q1,
 * q2), R = r, in closed form. With P = [[p11, p12], [p12, p22]] and s = bb^2 / r, the Riccati
 * equation A'P + P A - P B B'P / r + Q = 0 is, entry by entry:
 *   (1,1)  s p12^2 - 2 a1 p12 - q1 = 0
 *   (2,2)  s p22^2 - 2 a2 p22 - (2 p12 + q2) = 0
 *   (1,2)  p11 = s p12 p22 - a2 p12 - a1 p22
 * The stabilizing P takes the positive roots: the closed loop A - B K is then [[0, 1],
 * [-sqrt(a1^2 + s q1), -sqrt(a2^2 + s (2 p12 + q2))]], both coefficients negative (Hurwitz),
 * and K = B'P / r = (bb / r) [p12, p22]. Returns the largest residual of the three equations. */
static double lqr_gain(double a1, double a2, double bb, double q1, double q2, double r,
                       double k[2]) {
    double s = bb * bb / r;
    double p12 = positive_root(s, a1, q1);
    double p22 = positive_root(s, a2, 2.0 * p12 + q2);
    double p11 = s * p12 * p22 - a2 * p12 - a1 * p22;
    k[0] = bb / r * p12;
    k[1] = bb / r * p22;
    /* A'P + P A - s P e2 e2' P + Q, the entries (1,1), (1,2), (2,2). */
    double e11 = 2.0 * a1 * p12 - s * p12 * p12 + q1;
    double e12 = p11 + a2 * p12 + a1 * p22 - s * p12 * p22;
    double e22 = 2.0 * p12 + 2.0 * a2 * p22 - s * p22 * p22 + q2;
    return fmax(fabs(e11), fmax(fabs(e12), fabs(e22)));
}

static double env_or(const char *name, double otherwise) {
    const char *v = getenv(name);
    return v && *v ? atof(v) : otherwise;
}

static int fail(hil_link *link, const char *what) {
    fprintf(stderr, "pendulum: %s\n", what);
    hil_close(link);
    return 1;
}

int main(int argc, char **argv) {
    double inertia = M * L * L, k[2];
    double a1 = -(G / L) * cos(THETA_REF), a2 = -B / inertia, bb = 1.0 / inertia;
    double residual = lqr_gain(a1, a2, bb, Q1, Q2, R, k);
    double u_ref = M * G * L * sin(THETA_REF);
    if (!(residual < 1e-9)) {
        fprintf(stderr, "pendulum: the Riccati solution's residual is %.3e, over 1e-9\n",
                residual);
        return 1;
    }
    if (argc > 1 && strcmp(argv[1], "--gains") == 0) {
        printf("%.17g %.17g\n", k[0], k[1]);
        return 0;
    }

    char err[512];
    hil_link *link = hil_model_controller_open(getenv("HIL_RUN_ID"), getenv("HIL_IOX2_PREFIX"),
                                               getenv("HIL_IOX2_ROOT"), NULL, NULL, err,
                                               sizeof err);
    if (!link) {
        fprintf(stderr, "pendulum: %s\n", err);
        return 1;
    }
    int theta = hil_signal_index(link, "theta"), omega = hil_signal_index(link, "omega");
    int u = hil_input_index(link, "u"), n_inputs = hil_input_count(link);
    const char *missing = theta < 0   ? "output `theta`"
                          : omega < 0 ? "output `omega`"
                          : u < 0     ? "input `u`"
                                      : NULL;
    if (missing) {
        const char *outputs = getenv("HIL_MODEL_OUTPUTS"), *inputs = getenv("HIL_MODEL_INPUTS");
        snprintf(err, sizeof err, "the model has no %s (HIL_MODEL_OUTPUTS=%s, HIL_MODEL_INPUTS=%s)",
                 missing, outputs ? outputs : "", inputs ? inputs : "");
        return fail(link, err);
    }
    /* Every other input of the model is held at 0. */
    double in[HIL_MAX_SIGNALS] = {0};

    double peer_timeout = env_or("HIL_PEER_TIMEOUT", 30.0);
    /* The protocol's other end: a Signals answered at or past the duration. */
    double duration = env_or("HIL_DURATION", INFINITY);
    double half_step = 0.5 / env_or("HIL_PLANT_RATE", 1000.0);
    uint64_t heard_ns = hil_now_ns();
    unsigned long answered = 0;
    hil_signals s;
    for (;;) {
        int got = hil_wait_signals(link, &s, 100000000u); /* 100 ms */
        if (got < 0) return fail(link, hil_last_error(link));
        if (got == 0) {
            double silent = (double)(hil_now_ns() - heard_ns) / 1e9;
            if (silent > peer_timeout) {
                char why[256];
                unsigned long long refused = hil_rejected(link, why, sizeof why);
                if (refused)
                    snprintf(err, sizeof err,
                             "no Signals to answer for %.1f s, %llu refused (the last: %s)",
                             silent, refused, why);
                else
                    snprintf(err, sizeof err, "no Signals for %.1f s: the plant is gone", silent);
                return fail(link, err);
            }
            continue;
        }
        heard_ns = hil_now_ns();
        if (s.flags & HIL_REQUEST) {
            uint64_t t0 = hil_now_ns();
            double e_theta = s.values[theta] - THETA_REF, e_omega = s.values[omega];
            in[u] = u_ref - k[0] * e_theta - k[1] * e_omega;
            if (hil_send_inputs(link, &s, in, (size_t)n_inputs, hil_now_ns() - t0) < 0)
                return fail(link, hil_last_error(link));
            answered++;
            if (s.sim_time >= duration - half_step) break;
        }
        if (s.flags & HIL_END_OF_RUN) break;
    }
    fprintf(stderr, "pendulum: end of the run, %lu Signals answered, %llu refused\n", answered,
            (unsigned long long)hil_rejected(link, NULL, 0));
    hil_close(link);
    return 0;
}
