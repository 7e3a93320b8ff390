/* controller_setup.h - what the controller FMUs (AdaptiveController, AdaptiveController2x2) share
 * to set their law up from FMU parameters: G0 from its sections (the realization of
 * controller/sections.py), exact ZOH by expm.c, the high-frequency gain of eq. (10), the Laguerre
 * filter bank of eq. (5) at h, and the section parameters' value references (G0_sections 200,
 * section k: order 300 + 10 k, num_j 301 + 10 k + j, den_j 304 + 10 k + j).
 */
#ifndef CONTROLLER_SETUP_H
#define CONTROLLER_SETUP_H

#include "fmu_common.h"

#include <stdint.h>

#define NSEC 8             /* sections of G0 */
#define N0MAX (2 * NSEC)
#define VR_NSEC 200
#define VR_SEC0 300

typedef struct {
    int32_t nsec;
    int32_t order[NSEC];
    double num[NSEC][3], den[NSEC][3];
} G0Sections;

/* Exact ZOH of x' = A x + b u at h: Phi (if not NULL), Gamma, first column of Phi (if col0). */
int cs_zoh(int n, const double *A, const double *b, double h, double *Phi, double *Gam, double *col0);
/* G0 of the sections, analytic in Re s >= -delta0/2: A (row stride N0MAX), B, C, D, order n0. */
Status cs_realize(Instance *inst, const G0Sections *s, double delta0, double *A, double *B, double *C, double *D,
                  int *n0);
/* High-frequency gain of (A (n0 x n0, dense), B, C, D): D or the first nonzero C A^k B (0: none). */
double cs_hf_gain(int n0, const double *A, const double *B, const double *C, double D);
/* Laguerre bank of eq. (5) at h: gam (n), first column col (n) of exp(A_L h); 0 on success. */
int cs_laguerre(int n, double lam, double h, double *gam, double *col);
/* Checks of the parameters both controller FMUs share (ST_OK or a logged error). */
Status cs_check_law(Instance *inst, int32_t N, int32_t nmax, double lam, double delta0, double h, double P0,
                    double p_min, double theta_max);
/* doStep's step must be the h the filters are discretized at. */
Status cs_check_step(Instance *inst, int ready, double step, double h);
/* The Int32 parameters both share: N (VR 100), monitor_every (VR 112), G0's sections. */
Status cs_get_int(Instance *inst, int32_t N, int32_t monitor_every, const G0Sections *g0, unsigned vr, int32_t *v);
Status cs_set_int(Instance *inst, int32_t *N, int32_t *monitor_every, G0Sections *g0, unsigned vr, int32_t v);
/* Section parameters: 1 if vr is one of them (value read or written), 0 if not. */
int cs_sections_get_real(const G0Sections *s, unsigned vr, double *v);
int cs_sections_set_real(G0Sections *s, unsigned vr, double v);
int cs_sections_get_int(const G0Sections *s, unsigned vr, int32_t *v);
int cs_sections_set_int(G0Sections *s, unsigned vr, int32_t v);

#endif
