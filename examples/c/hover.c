/* hover.c: a controller of the hil rig in C, through libhil_ffi.so and hil.h.
 *
 * A cascaded PD: position errors to the tilt and thrust that correct them, tilt errors to
 * moments, then the inverse mixer of eq. (25) with the rotor limits; it hovers at (or flies
 * between) the paper's waypoints, (0,0,0) -> (0.5,1,1) at 10 s -> (0,0,1) at 20 s, on the same
 * quintic reference the rig logs. Table I's parameters are written in below.
 *
 *   cc examples/c/hover.c -Iffi/include -Ltarget/debug -lhil_ffi -Wl,-rpath,$PWD/target/debug -lm -o hover
 *   hil run --sync lockstep --controller-cmd ./hover
 *
 * The run comes from the environment `hil run` sets (HIL_RUN_ID, HIL_IOX2_PREFIX, HIL_IOX2_ROOT,
 * HIL_WAIT, HIL_PEER_TIMEOUT: docs/contract.md). Exit 0 at the end of the run, 1 on an error. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "hil.h"

/* Table I (m, g, inertias, lift b, drag d, arm l) and the rotor limit 4 b w_max^2 = 2 m g. */
static const double M = 1.0, G = 9.81, IX = 8.1e-3, IY = 8.1e-3, IZ = 14.2e-3;
static const double B = 54.2e-6, D = 4.1e-6, L = 0.24;

/* Position loop (rad/s: about 1.4), attitude loop (about 10), yaw loop. */
static const double KP = 2.0, KD = 2.8, KP_ATT = 100.0, KD_ATT = 20.0, KP_YAW = 25.0, KD_YAW = 10.0;

struct ref { double p[3], v[3], psi; };

/* The paper's waypoints joined by s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, held at the ends. */
static struct ref reference(double t) {
    static const double T[3] = {0.0, 10.0, 20.0};
    static const double P[3][3] = {{0, 0, 0}, {0.5, 1, 1}, {0, 0, 1}};
    struct ref r = {{0}, {0}, 0.0};
    int k = t < T[1] ? 0 : 1;
    if (t <= T[0] || t >= T[2]) {
        const double *w = P[t <= T[0] ? 0 : 2];
        for (int i = 0; i < 3; i++) r.p[i] = w[i];
        return r;
    }
    double dur = T[k + 1] - T[k], tau = (t - T[k]) / dur, t2 = tau * tau, t3 = t2 * tau;
    double s = t3 * (10.0 - 15.0 * tau + 6.0 * t2);
    double ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2) / dur;
    for (int i = 0; i < 3; i++) {
        r.p[i] = P[k][i] + (P[k + 1][i] - P[k][i]) * s;
        r.v[i] = (P[k + 1][i] - P[k][i]) * ds;
    }
    return r;
}

static double clamp_speed(double w2, double w_max) {
    if (!(w2 >= 0.0)) return 0.0; /* NaN too */
    return w2 > w_max * w_max ? w_max : sqrt(w2);
}

static void control(const hil_state *s, double omega[4]) {
    const double *x = s->x;
    struct ref r = reference(s->sim_time);
    double a[3];
    for (int i = 0; i < 3; i++) a[i] = KP * (r.p[i] - x[i]) + KD * (r.v[i] - x[3 + i]);
    double psi = x[8], c = cos(psi), sn = sin(psi);
    /* x'' = g (theta cos psi + phi sin psi), y'' = g (theta sin psi - phi cos psi) near hover. */
    double theta_d = (a[0] * c + a[1] * sn) / G;
    double phi_d = (a[0] * sn - a[1] * c) / G;
    double u1 = M * (G + a[2]) / (cos(x[6]) * cos(x[7]));
    double u2 = IX * (KP_ATT * (phi_d - x[6]) - KD_ATT * x[9]);
    double u3 = IY * (KP_ATT * (theta_d - x[7]) - KD_ATT * x[10]);
    double u4 = IZ * (KP_YAW * (r.psi - psi) - KD_YAW * x[11]);
    double lb = L * B, w_max = sqrt(2.0 * M * G / (4.0 * B));
    double t = u1 / (4.0 * B), rr = u2 / (2.0 * lb), p = u3 / (2.0 * lb), y = u4 / (4.0 * D);
    omega[0] = clamp_speed(t - p - y, w_max);
    omega[1] = clamp_speed(t - rr + y, w_max);
    omega[2] = clamp_speed(t + p - y, w_max);
    omega[3] = clamp_speed(t + rr + y, w_max);
}

int main(void) {
    char err[512];
    hil_link *link = hil_controller_open(getenv("HIL_RUN_ID"), getenv("HIL_IOX2_PREFIX"),
                                         getenv("HIL_IOX2_ROOT"), err, sizeof err);
    if (!link) {
        fprintf(stderr, "hover: %s\n", err);
        return 1;
    }
    const char *pt = getenv("HIL_PEER_TIMEOUT");
    double peer_timeout = pt ? atof(pt) : 30.0;
    double silent = 0.0;
    unsigned long answered = 0;
    hil_state s;
    for (;;) {
        int got = hil_wait_state(link, &s, 100000000u); /* 100 ms */
        if (got < 0) {
            fprintf(stderr, "hover: %s\n", hil_last_error(link));
            hil_close(link);
            return 1;
        }
        if (got == 0) {
            silent += 0.1;
            if (silent > peer_timeout) {
                fprintf(stderr, "hover: no State for %.1f s: the plant is gone\n", silent);
                hil_close(link);
                return 1;
            }
            continue;
        }
        silent = 0.0;
        if (s.flags & HIL_REQUEST) {
            uint64_t t0 = hil_now_ns();
            double omega[4];
            control(&s, omega);
            if (hil_send_command(link, &s, omega, hil_now_ns() - t0) < 0) {
                fprintf(stderr, "hover: %s\n", hil_last_error(link));
                hil_close(link);
                return 1;
            }
            answered++;
        }
        if (s.flags & HIL_END_OF_RUN) break;
    }
    fprintf(stderr, "hover: end of the run, %lu States answered\n", answered);
    hil_close(link);
    return 0;
}
