/* mimo_law.h - the coupled 2 x 2 adaptive law (the MIMO eqs. (10)-(18)); mathematics in
 * controller/mimo.py.
 *
 * ONE implementation, used by controller.mimo.CoupledAdaptiveController (through ctypes), by the
 * AdaptiveController2x2 FMU (fmus/c/controller2x2_model.c) and by the native run loop (the
 * vector native block entry points ctrl2_block_out / ctrl2_block_upd).  Built from the blocks of
 * law_blocks.h that the SISO law uses, with the same flags (no FMA, no re-association): the
 * results depend on this source only.  All state lives in one float64 workspace ws (scalars
 * first, then the arrays at the offsets of ctrl2_layout): a copy of ws is a complete snapshot.
 *
 * Two forms of the covariance, chosen at set-up (C2_MODE):
 *   0  general: Q is the packed lower triangle of order 4 (N + 1);
 *   1  common factor: every entry is G0_ki = M_ki g (one SISO g) and Q0 = q I.  Then
 *      phi_k = a_k (x) s with a_k = (tau0_i M_ki)_i and s = alpha[g[z]] (2 (N + 1)), the update
 *      w sum_k phi_k phi_k^T = w A (x) s s^T, A = V diag(mu) V^T, and in the coordinates
 *      (V (x) I) Q is block diagonal for ever: two packed blocks of order 2 (N + 1), each with
 *      one rank-one update per step (exactly the batch update, a quarter of the storage).
 */
#ifndef MIMO_LAW_H
#define MIMO_LAW_H

#include <stdint.h>

/* scalar slots of ws */
enum {
    C2_ND = 0,           /* n_d of eq. (17) */
    C2_H = 1,
    C2_ND_A = 2,         /* exp(-delta0 h) */
    C2_ND_B = 3,         /* (1 - exp(-delta0 h)) / delta0 */
    C2_PMIN = 4,
    C2_THMAX = 5,        /* per-axis ball radius (inf: no projection) */
    C2_ADAPT = 6,        /* 1: Theta and Q follow (16) this step (= active and not frozen) */
    C2_ACTIVE = 7,
    C2_U = 8,            /* u applied at the current step, 2 slots */
    C2_U_NEXT = 10,      /* saturated u for the next step, 2 slots */
    C2_U_RAW = 12,       /* unsaturated u for the next step, 2 slots */
    C2_TAU0 = 14,        /* 2 slots */
    C2_UMAX = 16,        /* 2 slots */
    C2_FROZEN = 18,
    C2_AUTO_ON = 19,     /* 1: switch on at t_on */
    C2_FREEZE_PENDING = 20,
    C2_T_ON = 21,
    C2_T_FREEZE = 22,    /* inf: never */
    C2_K = 23,           /* steps since reset */
    C2_MONITOR_EVERY = 24,
    C2_PENDING = 25,     /* 1: the last step's update of Q is still to be applied */
    C2_PEND_BETA = 26,   /* 2 slots: the betas of the two pending rank-one updates */
    C2_COEF = 28,        /* 4 slots: phi_k block (i, j) = coef[2k + i] chi[chain(k, i), j] */
    C2_V = 32,           /* mode 1: 4 slots, V[2 i + m] (orthogonal eigenvectors of A) */
    C2_CV = 36,          /* mode 1: 4 slots, c_km = (V^T a_k)_m at 2 k + m */
    C2_MU = 40,          /* mode 1: 2 slots, eigenvalues of A */
    C2_N_SCALARS = 48
};

/* signal slots (order = CoupledAdaptiveController.signal_names) */
enum {
    S2_U, S2_U1, S2_Z, S2_Z1, S2_EPS, S2_EPS1, S2_M2, S2_TH, S2_THX, S2_THY, S2_LMIN, S2_SAT, S2_SAT1,
    S2_Y, S2_Y1, S2_YH, S2_YH1, S2_PHI, S2_AD, S2_N
};

/* integer slots of iw */
enum {
    I2_N, I2_N0, I2_NE, I2_NC, I2_MODE,
    I2_EK = 5,           /* 4 slots: entry e is G0[k, i], k = iw[I2_EK + e] */
    I2_EI = 9,           /* 4 slots: i = iw[I2_EI + e] */
    I2_CH = 13,          /* 4 slots: chain of phi_k block i at 2 k + i (-1: zero) */
    I2_OFF = 17          /* offsets of the arrays, in the order of C2_ARRAYS */
};

/* the arrays of ws, in order (controller/mimo.py ARRAYS lists the same names) */
enum {
    A2_TH, A2_TH0, A2_X, A2_XS, A2_CHI, A2_C, A2_GAM, A2_F, A2_GC, A2_XIC, A2_PHIC, A2_GAMC,
    A2_XI0, A2_PHI0, A2_GAM0, A2_C0, A2_D0, A2_Q, A2_Q0, A2_PHI, A2_G, A2_DTH, A2_V, A2_T0, A2_S, A2_GP,
    A2_COUNT
};
#define I2_COUNT (I2_OFF + A2_COUNT)

/* One coupled controller: workspace, offsets, signals, lambda_min scratch (npar^2 + 4 npar). */
typedef struct {
    double *ws;
    const int64_t *iw;
    double *sig;
    double *work;
    double io[4];        /* io[0]: t for ctrl2_output_p; io[1], io[2]: y for ctrl2_update_p */
} ctrl2_t;

/* Fill iw (I2_COUNT entries) for n = N + 1, padded G0 order n0, ne nonzero entries, nc regressor
 * chains and the covariance mode; returns the size of ws. */
int64_t ctrl2_layout(int64_t n, int64_t n0, int64_t ne, int64_t nc, int64_t mode, int64_t *iw);
/* Back to t = 0: filter states, n_d, u zero; Theta = theta0; Q = Q0; flags as at start. */
void ctrl2_reset(ctrl2_t *c);
/* Recompute C2_ADAPT from the flags (after an event changed them). */
void ctrl2_flags(ctrl2_t *c);
/* (u_x, u_y)(t) into ws[C2_U], ws[C2_U + 1] (no direct feedthrough); t_on and t_freeze first. */
void ctrl2_output(ctrl2_t *c, double t);
/* Take the measured (y_x, y_y)(t_k) and advance to t_k + h. */
void ctrl2_update(ctrl2_t *c, double y0, double y1);
/* lambda_min(P), P = Q + p_min I (uses c->work). */
double ctrl2_lambda_min(ctrl2_t *c);
/* Apply a pending update of Q (call before reading Q from outside). */
void ctrl2_flush(ctrl2_t *c);
/* Store the first column of exp(A_L h) (n values) in the padded form the law reads. */
void ctrl2_set_c(ctrl2_t *c, const double *col);

/* ctypes entry points: one pointer argument, t and y in c->io. */
void ctrl2_output_p(ctrl2_t *c);
void ctrl2_update_p(ctrl2_t *c);

/* Vector native block (the co-simulation's native loop): y = (u_x, u_y) at t; u = (y_x, y_y). */
void ctrl2_block_out(void *handle, double t, double *y);
void ctrl2_block_upd(void *handle, const double *u);

#endif
