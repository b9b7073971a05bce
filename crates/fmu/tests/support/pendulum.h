/* The damped pendulum the tests of crates/fmu step, shared by its FMI 2.0 and FMI 3.0 FMUs
   (pendulum_fmi2.c, pendulum_fmi3.c), each with Model Exchange and Co-Simulation:

     d theta / dt = omega
     d omega / dt = (u - b omega) / (m l^2) - g / l sin(theta)

   parameters m, l, g, b, input u, outputs theta and omega (the continuous states) and
   y = m u + time. Two more parameters make it misbehave on purpose: from the time `nan_at` on,
   d omega / dt is NaN; at the first completed integrator step at or past `kick_at`, it asks for
   event mode, and its event iteration reverses omega (a state event of its own).

   Built with -DNX=0 it has no continuous states (theta and omega stay where they start, and
   y is algebraic in the input). Each call checks the mode it is made in, as FMI's state
   machine has it, so that a call out of order fails the test that makes it. */

#ifndef PENDULUM_H
#define PENDULUM_H

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef NX
#define NX 2
#endif

/* The value references, as the model descriptions of crates/fmu/tests/me.rs declare them. */
enum {
    VR_M,
    VR_L,
    VR_G,
    VR_B,
    VR_U,
    VR_THETA,
    VR_OMEGA,
    VR_DER_THETA,
    VR_DER_OMEGA,
    VR_NAN_AT,
    VR_KICK_AT,
    VR_Y,
    VR_TIME,
    N_VR
};

typedef enum {
    MODE_INSTANTIATED,
    MODE_INITIALIZATION,
    MODE_EVENT,
    MODE_CONTINUOUS,
    MODE_STEP,
    MODE_TERMINATED
} Mode;

static const char *mode_name(Mode m) {
    switch (m) {
    case MODE_INSTANTIATED: return "Instantiated";
    case MODE_INITIALIZATION: return "Initialization Mode";
    case MODE_EVENT: return "Event Mode";
    case MODE_CONTINUOUS: return "Continuous-Time Mode";
    case MODE_STEP: return "Step Mode";
    case MODE_TERMINATED: return "Terminated";
    }
    return "?";
}

typedef struct Pendulum Pendulum;

struct Pendulum {
    double v[N_VR];
    int kicked;
    int co_simulation;
    Mode mode;
    /* How the FMI version's file logs an error (set by it). */
    void (*log_error)(Pendulum *p, const char *message);
    char name[128];
};

static void fail(Pendulum *p, const char *format, ...) {
    char message[512];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    if (p->log_error) {
        p->log_error(p, message);
    }
}

/* Zero unless `p` is in one of the modes of `mask` (bits of Mode); the error is logged. */
static int in_mode(Pendulum *p, const char *call, unsigned mask) {
    if (mask & (1u << p->mode)) {
        return 1;
    }
    fail(p, "%s called in %s", call, mode_name(p->mode));
    return 0;
}

#define BIT(m) (1u << (m))
/* Where the model equations may be evaluated (Model Exchange). */
#define EVALUATE (BIT(MODE_INITIALIZATION) | BIT(MODE_EVENT) | BIT(MODE_CONTINUOUS))

static void pendulum_reset(Pendulum *p) {
    memset(p->v, 0, sizeof p->v);
    p->v[VR_M] = 1.0;
    p->v[VR_L] = 1.0;
    p->v[VR_G] = 9.81;
    p->v[VR_B] = 0.1;
    p->v[VR_THETA] = 0.5;
    p->v[VR_OMEGA] = 0.0;
    p->v[VR_NAN_AT] = 1e300;
    p->v[VR_KICK_AT] = 1e300;
    p->kicked = 0;
    p->mode = MODE_INSTANTIATED;
}

static void pendulum_derivatives(const Pendulum *p, const double x[2], double dx[2]) {
    const double *v = p->v;
    dx[0] = x[1];
    dx[1] = (v[VR_U] - v[VR_B] * x[1]) / (v[VR_M] * v[VR_L] * v[VR_L]) -
            v[VR_G] / v[VR_L] * sin(x[0]);
    if (v[VR_TIME] >= v[VR_NAN_AT]) {
        dx[1] = NAN;
    }
}

/* The computed variables from the states, the inputs and the time. */
static void pendulum_update(Pendulum *p) {
    double x[2] = {p->v[VR_THETA], p->v[VR_OMEGA]}, dx[2];
    pendulum_derivatives(p, x, dx);
    p->v[VR_DER_THETA] = NX ? dx[0] : 0.0;
    p->v[VR_DER_OMEGA] = NX ? dx[1] : 0.0;
    p->v[VR_Y] = p->v[VR_M] * p->v[VR_U] + p->v[VR_TIME];
}

static int pendulum_get(Pendulum *p, const unsigned vr[], size_t n, double value[]) {
    pendulum_update(p);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR) {
            fail(p, "get: no variable has the value reference %u", vr[i]);
            return 0;
        }
        value[i] = p->v[vr[i]];
    }
    return 1;
}

static int pendulum_set(Pendulum *p, const unsigned vr[], size_t n, const double value[]) {
    int before_end_of_init = p->mode == MODE_INSTANTIATED || p->mode == MODE_INITIALIZATION;
    for (size_t i = 0; i < n; i++) {
        unsigned r = vr[i];
        int ok;
        switch (r) {
        case VR_U: ok = p->mode != MODE_TERMINATED; break;
        case VR_M: case VR_L: case VR_G: case VR_B: case VR_NAN_AT: case VR_KICK_AT:
        case VR_THETA: case VR_OMEGA: ok = before_end_of_init; break;
        default: ok = 0;
        }
        if (!ok) {
            fail(p, "set: the variable of value reference %u cannot be set in %s", r,
                 mode_name(p->mode));
            return 0;
        }
        p->v[r] = value[i];
    }
    return 1;
}

static int pendulum_set_states(Pendulum *p, const double x[], size_t nx) {
    if (nx != NX) {
        fail(p, "setContinuousStates: nx = %zu, the model has %d", nx, NX);
        return 0;
    }
    if (NX) {
        p->v[VR_THETA] = x[0];
        p->v[VR_OMEGA] = x[1];
    }
    return 1;
}

static int pendulum_get_states(Pendulum *p, double x[], size_t nx) {
    if (nx != NX) {
        fail(p, "getContinuousStates: nx = %zu, the model has %d", nx, NX);
        return 0;
    }
    if (NX) {
        x[0] = p->v[VR_THETA];
        x[1] = p->v[VR_OMEGA];
    }
    return 1;
}

static int pendulum_get_derivatives(Pendulum *p, double dx[], size_t nx) {
    if (nx != NX) {
        fail(p, "getDerivatives: nx = %zu, the model has %d", nx, NX);
        return 0;
    }
    if (NX) {
        double x[2] = {p->v[VR_THETA], p->v[VR_OMEGA]};
        pendulum_derivatives(p, x, dx);
    }
    return 1;
}

/* The event indicator (theta: a zero crossing at the bottom); the rig does not ask for it. */
static int pendulum_get_event_indicators(Pendulum *p, double z[], size_t nz) {
    if (nz > 1) {
        fail(p, "getEventIndicators: nz = %zu, the model has at most 1", nz);
        return 0;
    }
    if (nz == 1) {
        z[0] = p->v[VR_THETA];
    }
    return 1;
}

static int pendulum_kick_due(const Pendulum *p) {
    return !p->kicked && p->v[VR_TIME] >= p->v[VR_KICK_AT];
}

/* One iteration of the event iteration: reverses omega if the kick is due. */
static void pendulum_discrete(Pendulum *p, int *values_changed) {
    *values_changed = 0;
    if (pendulum_kick_due(p)) {
        p->v[VR_OMEGA] = -p->v[VR_OMEGA];
        p->kicked = 1;
        *values_changed = 1;
    }
}

/* Co-Simulation: one classic RK4 step, as the rig takes it for Model Exchange, then the kick. */
static void pendulum_do_step(Pendulum *p, double t, double h) {
    if (NX) {
        double x[2] = {p->v[VR_THETA], p->v[VR_OMEGA]}, xs[2], k1[2], k2[2], k3[2], k4[2];
        double half = 0.5 * h, sixth = h / 6.0;
        p->v[VR_TIME] = t;
        pendulum_derivatives(p, x, k1);
        for (int i = 0; i < 2; i++) xs[i] = x[i] + half * k1[i];
        p->v[VR_TIME] = t + half;
        pendulum_derivatives(p, xs, k2);
        for (int i = 0; i < 2; i++) xs[i] = x[i] + half * k2[i];
        pendulum_derivatives(p, xs, k3);
        for (int i = 0; i < 2; i++) xs[i] = x[i] + h * k3[i];
        p->v[VR_TIME] = t + h;
        pendulum_derivatives(p, xs, k4);
        for (int i = 0; i < 2; i++) x[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        p->v[VR_THETA] = x[0];
        p->v[VR_OMEGA] = x[1];
    }
    p->v[VR_TIME] = t + h;
    int changed;
    pendulum_discrete(p, &changed);
}

#endif
