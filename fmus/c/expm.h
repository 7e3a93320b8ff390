/* expm.h - matrix exponential, Pade [13/13] with scaling and squaring. */
#ifndef EXPM_H
#define EXPM_H

/* E = expm(A) for the n x n row-major matrix A.  work: 6 n^2 doubles, ipiv: n ints.
 * Returns 0 on success, -1 if the Pade denominator is singular or a result is not finite. */
int expm_pade13(int n, const double *A, double *E, double *work, int *ipiv);

#endif
