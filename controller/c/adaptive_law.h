/* adaptive_law.h - the controllers' per-step law (eqs. (15)-(18) of the paper in discrete time).
 *
 * ONE implementation, used by controller.AdaptiveController / FixedController (through ctypes),
 * by the AdaptiveController FMU (fmus/c/controller_model.c) and by the native run loop of the
 * co-simulation master.  All state lives in one float64 workspace ws (scalars first, then the
 * arrays at the offsets of ctrl_layout), so a copy of ws is a complete snapshot of the controller.
 * No allocation, no libc beyond sqrt.  Compiled with -O2 -ffp-contract=off (no fused
 * multiply-add, no re-association): the results depend on this source only, not on the
 * instruction set (the vector code below fixes the summation order explicitly).
 */
#ifndef ADAPTIVE_LAW_H
#define ADAPTIVE_LAW_H

#include <stdint.h>

/* scalar slots of ws */
enum {
    CL_U = 0,            /* u applied at the current step (set by ctrl_output) */
    CL_U_NEXT = 1,       /* saturated u for the next step */
    CL_U_RAW = 2,        /* unsaturated -tau0 theta^T alpha[z] for the next step */
    CL_ND = 3,           /* n_d of eq. (17) */
    CL_H = 4,            /* communication step */
    CL_TAU0 = 5,
    CL_D0 = 6,           /* feedthrough of G0 */
    CL_ND_A = 7,         /* exp(-delta0 h) */
    CL_ND_B = 8,         /* (1 - exp(-delta0 h)) / delta0 */
    CL_PMIN = 9,
    CL_SIGMA = 10,
    CL_THMAX = 11,       /* inf: no projection */
    CL_UMAX = 12,
    CL_ADAPT = 13,       /* 1: theta and P follow (16) this step (= adapts and active and not frozen) */
    CL_ADAPTS = 14,      /* 1: AdaptiveController, 0: FixedController */
    CL_ACTIVE = 15,      /* 1: u is applied */
    CL_FROZEN = 16,
    CL_AUTO_ON = 17,     /* 1: switch on at t_on */
    CL_FREEZE_PENDING = 18, /* 1: freeze at t_freeze */
    CL_T_ON = 19,
    CL_T_FREEZE = 20,
    CL_K = 21,           /* steps taken since reset */
    CL_MONITOR_EVERY = 22, /* steps between lambda_min(P) evaluations (0: never) */
    CL_RESET_BELOW = 23, /* covariance resetting threshold (-inf: off) */
    CL_RESETS = 24,      /* number of covariance resets */
    CL_PENDING = 25,     /* 1: Q - beta gp gp^T is the covariance (update not yet applied to Q) */
    CL_PEND_BETA = 26,
    CL_N_SCALARS = 32
};

/* signal slots (order = controller signal_names) */
enum {
    CS_U, CS_Z, CS_EPS, CS_M2, CS_TH, CS_LMIN, CS_SAT, CS_Y, CS_YH, CS_PHI, CS_AD, CS_N
};

/* integer slots of iw: n, n0, then the offsets of the arrays in ws */
enum {
    CI_N, CI_N0, CI_TH, CI_X, CI_CHI, CI_XI0, CI_XI, CI_C, CI_GAM, CI_F, CI_GC, CI_PHI0, CI_GAM0, CI_C0,
    CI_Q, CI_G, CI_T, CI_T0, CI_TH0, CI_Q0, CI_GP, CI_COUNT
};

/* One controller: its workspace, offsets, signals and the lambda_min scratch (n*n + 4n doubles). */
typedef struct {
    double *ws;
    const int64_t *iw;
    double *sig;
    double *work;
    double io[2];        /* io[0]: t for ctrl_output_p, io[1]: y for ctrl_update_p */
} ctrl_t;

/* Fill iw (CI_COUNT entries) for n = N + 1 parameters and a G0 of order n0; returns the size of ws. */
int64_t ctrl_layout(int64_t n, int64_t n0, int64_t *iw);
/* Back to t = 0: filter states, n_d, u zero; theta = theta0; Q = Q0 (adaptive); flags as at start. */
void ctrl_reset(ctrl_t *c);
/* u(t) (no direct feedthrough): switches on at t_on and freezes at t_freeze first. */
double ctrl_output(ctrl_t *c, double t);
/* Take the measured y(t_k) (with the u of ctrl_output(t_k) applied) and advance to t_k + h. */
void ctrl_update(ctrl_t *c, double y);
/* lambda_min(P), P = Q + p_min I (uses c->work). */
double ctrl_lambda_min(ctrl_t *c);
/* Apply a pending update of Q (call before reading Q from outside). */
void ctrl_flush(ctrl_t *c);
/* Store the first column c of exp(A_L h) (n values) in the padded form the law reads. */
void ctrl_set_c(ctrl_t *c, const double *col);
/* Recompute CL_ADAPT from the flags (after an event changed them). */
void ctrl_flags(ctrl_t *c);

/* ctypes entry points: one pointer argument, t and y passed in c->io (no argument conversion). */
double ctrl_output_p(ctrl_t *c);
void ctrl_update_p(ctrl_t *c);

#endif
