/* expm.c - matrix exponential by the [13/13] Pade approximant with scaling and
 * squaring (Higham, "The scaling and squaring method for the matrix exponential
 * revisited", SIAM J. Matrix Anal. Appl. 26 (2005)).  Degree 13 with
 * ||A 2^-s||_1 <= theta_13 gives double-precision accuracy for any A. */
#include "expm.h"

#include <math.h>
#include <string.h>

static void matmul(int n, const double *X, const double *Y, double *Z)
{
    for (int i = 0; i < n; i++) {
        double *z = Z + (size_t)i * n;
        for (int j = 0; j < n; j++) z[j] = 0.0;
        for (int k = 0; k < n; k++) {
            double x = X[(size_t)i * n + k];
            if (x == 0.0) continue;   /* our matrices are block triangular: skip the zeros */
            const double *y = Y + (size_t)k * n;
            for (int j = 0; j < n; j++) z[j] += x * y[j];
        }
    }
}

/* Solve P X = Q in place (Q becomes X) by LU with partial pivoting; P is overwritten. */
static int solve(int n, double *P, double *Q, int *ipiv)
{
    for (int k = 0; k < n; k++) {
        int p = k;
        double big = fabs(P[(size_t)k * n + k]);
        for (int i = k + 1; i < n; i++)
            if (fabs(P[(size_t)i * n + k]) > big) { big = fabs(P[(size_t)i * n + k]); p = i; }
        if (big == 0.0) return -1;
        ipiv[k] = p;
        if (p != k)
            for (int j = 0; j < n; j++) {
                double t = P[(size_t)k * n + j]; P[(size_t)k * n + j] = P[(size_t)p * n + j]; P[(size_t)p * n + j] = t;
                t = Q[(size_t)k * n + j]; Q[(size_t)k * n + j] = Q[(size_t)p * n + j]; Q[(size_t)p * n + j] = t;
            }
        double piv = P[(size_t)k * n + k];
        for (int i = k + 1; i < n; i++) {
            double l = P[(size_t)i * n + k] / piv;
            if (l == 0.0) continue;
            for (int j = k + 1; j < n; j++) P[(size_t)i * n + j] -= l * P[(size_t)k * n + j];
            for (int j = 0; j < n; j++) Q[(size_t)i * n + j] -= l * Q[(size_t)k * n + j];
        }
    }
    for (int k = n - 1; k >= 0; k--) {
        double piv = P[(size_t)k * n + k];
        for (int j = 0; j < n; j++) {
            double s = Q[(size_t)k * n + j];
            for (int i = k + 1; i < n; i++) s -= P[(size_t)k * n + i] * Q[(size_t)i * n + j];
            Q[(size_t)k * n + j] = s / piv;
        }
    }
    return 0;
}

int expm_pade13(int n, const double *A, double *E, double *work, int *ipiv)
{
    static const double b[14] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                 1187353796428800.0, 129060195264000.0, 10559470521600.0,
                                 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0,
                                 960960.0, 16380.0, 182.0, 1.0};
    const double theta13 = 5.371920351148152;
    const size_t nn = (size_t)n * n;
    double *As = work, *A2 = work + nn, *A4 = work + 2 * nn, *A6 = work + 3 * nn;
    double *U = work + 4 * nn, *V = work + 5 * nn;

    double norm1 = 0.0;
    for (int j = 0; j < n; j++) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += fabs(A[(size_t)i * n + j]);
        if (s > norm1) norm1 = s;
    }
    if (!isfinite(norm1)) return -1;
    int sq = 0;
    if (norm1 > theta13) sq = (int)ceil(log2(norm1 / theta13));
    double scale = ldexp(1.0, -sq);
    for (size_t i = 0; i < nn; i++) As[i] = A[i] * scale;

    matmul(n, As, As, A2);
    matmul(n, A2, A2, A4);
    matmul(n, A4, A2, A6);

    /* U = As (A6 (b13 A6 + b11 A4 + b9 A2) + b7 A6 + b5 A4 + b3 A2 + b1 I) */
    for (size_t i = 0; i < nn; i++) E[i] = b[13] * A6[i] + b[11] * A4[i] + b[9] * A2[i];
    matmul(n, A6, E, U);
    for (size_t i = 0; i < nn; i++) U[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i];
    for (int i = 0; i < n; i++) U[(size_t)i * n + i] += b[1];
    memcpy(E, U, nn * sizeof *E);
    matmul(n, As, E, U);
    /* V = A6 (b12 A6 + b10 A4 + b8 A2) + b6 A6 + b4 A4 + b2 A2 + b0 I */
    for (size_t i = 0; i < nn; i++) E[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i];
    matmul(n, A6, E, V);
    for (size_t i = 0; i < nn; i++) V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i];
    for (int i = 0; i < n; i++) V[(size_t)i * n + i] += b[0];

    /* (V - U) E = (V + U); As and A2 are free now and hold P and Q */
    double *P = As, *Q = A2;
    for (size_t i = 0; i < nn; i++) { P[i] = V[i] - U[i]; Q[i] = V[i] + U[i]; }
    if (solve(n, P, Q, ipiv)) return -1;
    for (int k = 0; k < sq; k++) {
        matmul(n, Q, Q, A4);
        memcpy(Q, A4, nn * sizeof *Q);
    }
    for (size_t i = 0; i < nn; i++) {
        if (!isfinite(Q[i])) return -1;
        E[i] = Q[i];
    }
    return 0;
}
