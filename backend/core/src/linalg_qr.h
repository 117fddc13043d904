/* Private: Householder QR of W^T (m x 6), fixed size, for the particular solution W+ f and the nullspace of W. */
#ifndef CSPR_LINALG_QR_H
#define CSPR_LINALG_QR_H

#include "cspr/limits.h"
#include "cspr/status.h"

typedef struct {
    int m;
    double v[CSPR_DOF][CSPR_MAX_CABLES]; /* Householder vectors (entries j..m-1 used for reflector j) */
    double beta[CSPR_DOF];               /* H_j = I - beta_j v_j v_j^T */
    double R[CSPR_DOF][CSPR_DOF];        /* upper triangular factor, W^T = Q [R ; 0] */
    double r_inv[CSPR_DOF];              /* 1 / R[j][j] */
} cspr_qr_wt;

/* Factor W^T where W is 6 x m row-major (m in [6, 16]). CSPR_RANK_DEFICIENT when |R_jj| <= 1e-10 ||W||_F. */
cspr_status cspr_qr_wt_factor(const double *W, int m, cspr_qr_wt *qr);

/* t = W+ g (minimum-norm solution of W t = g), t of length m. */
void cspr_qr_wt_pinv_apply(const cspr_qr_wt *qr, const double g[CSPR_DOF], double *t);

/* x = (W^T)+ y, the least-squares solution of W^T x = y (x of length 6, y of length m). */
void cspr_qr_wt_lstsq(const cspr_qr_wt *qr, const double *y, double x[CSPR_DOF]);

/* The same x by the semi-normal equations, R^T R x = W y with the R of this factorisation (W the 6 x m matrix that
 * was factored). Faster (no reflector chain); its error grows with cond(W)^2 instead of cond(W): on CoGiRo's W it
 * is below 1e-14 of the Householder solve, below 1e-10 for cond(W) up to 1e4 (tests/test_linalg_qr.c), which is
 * what the controller's joint-error mapping needs. */
void cspr_qr_wt_lstsq_seminormal(const cspr_qr_wt *qr, const double *W, const double *y, double x[CSPR_DOF]);

/* Orthonormal basis of null(W): the last m - 6 columns of Q, written m x (m - 6) row-major. */
void cspr_qr_wt_nullspace(const cspr_qr_wt *qr, double *N);

/* Both at once: t = W+ g and N, bit-identical to pinv_apply then nullspace, faster for m = 8. */
void cspr_qr_wt_pinv_nullspace(const cspr_qr_wt *qr, const double g[CSPR_DOF], double *t, double *N);

#endif
