/* Householder QR of W^T, fixed size (m <= 16), no allocation. About 860 flops for m = 8.
 * The factorisation keeps 1 / R_jj: the triangular solves (forward for W+ g, back for (W^T)+ y) then multiply
 * instead of divide, which takes six ~14-cycle divisions off their dependency chains (the reciprocals are six
 * independent divisions at factor time). Not bit-identical to dividing: within one rounding per step (the TD
 * golden suite holds to 1e-9 N; Table I moves by ~1e-11 of each figure's scale). */
#include "linalg_qr.h"

#include <math.h>

#define RANK_TOL 1e-10 /* relative to ||W||_F */

/* The factorisation for a given m; inlined with m = 8 (the design case) so the compiler can unroll it. */
static inline __attribute__((always_inline)) cspr_status factor_impl(const double *W, const int m, cspr_qr_wt *qr)
{
    qr->m = m;
    /* A = W^T stored by columns: A[j][i] = W[j][i] (column j of W^T is row j of W). */
    double A[CSPR_DOF][CSPR_MAX_CABLES];
    /* ||W||_F^2 as six row sums added pairwise: one chain of 6 m dependent additions sat in front of the first
     * rank test. (It only sets the rank tolerance; the factors themselves do not depend on its rounding.) */
    double rows[CSPR_DOF];
    _Pragma("GCC unroll 6")
    for (int j = 0; j < CSPR_DOF; ++j) {
        double r = 0.0;
        _Pragma("GCC unroll 16")
        for (int i = 0; i < m; ++i) {
            A[j][i] = W[j * m + i];
            r += A[j][i] * A[j][i];
        }
        rows[j] = r;
    }
    const double norm2 = ((rows[0] + rows[1]) + (rows[2] + rows[3])) + (rows[4] + rows[5]);
    const double tol = RANK_TOL * sqrt(norm2);
    if (!(norm2 > 0.0)) return CSPR_RANK_DEFICIENT;

    /* cn[k] = |A_k[j:]|^2, downdated as the reflectors go (H_j keeps |A_k[j:]|, so |A_k[j+1:]|^2 = cn[k] - A_kj^2):
     * the next column's norm is then one multiply-subtract after its update instead of a chain of m - j - 1 dependent
     * additions. Recomputed from the entries when the downdate cancels more than a factor 10 (the rounding of the
     * difference would then exceed ~10 eps of it). */
    double cn[CSPR_DOF];
    for (int j = 0; j < CSPR_DOF; ++j) cn[j] = rows[j];
    _Pragma("GCC unroll 6")
    for (int j = 0; j < CSPR_DOF; ++j) {
        double s = cn[j];
        const double xnorm = sqrt(s);
        double *v = qr->v[j];
        if (!(xnorm > tol)) return CSPR_RANK_DEFICIENT;
        const double alpha = (A[j][j] > 0.0) ? -xnorm : xnorm; /* avoids cancellation in v_0 */
        for (int i = 0; i < j; ++i) v[i] = 0.0;
        _Pragma("GCC unroll 16")
        for (int i = j; i < m; ++i) v[i] = A[j][i];
        v[j] -= alpha;
        /* v^T v = s - 2 alpha x_j + alpha^2 = 2 (s - alpha x_j) with alpha^2 = s: beta = 2 / v^T v without a second
         * chain of m - j dependent additions. -alpha x_j >= 0 (alpha has the sign opposite to x_j): no cancellation,
         * a few roundings, as accurate as the sum. */
        const double beta = 1.0 / (s - alpha * A[j][j]);
        qr->beta[j] = beta;
        /* apply H_j to the remaining columns */
        for (int k = j + 1; k < CSPR_DOF; ++k) {
            double d = 0.0;
            _Pragma("GCC unroll 16")
            for (int i = j; i < m; ++i) d += v[i] * A[k][i];
            d *= beta;
            _Pragma("GCC unroll 16")
            for (int i = j; i < m; ++i) A[k][i] -= d * v[i];
            const double down = cn[k] - A[k][j] * A[k][j];
            if (down > 0.1 * cn[k]) {
                cn[k] = down;
            } else {
                double r = 0.0;
                _Pragma("GCC unroll 16")
                for (int i = j + 1; i < m; ++i) r += A[k][i] * A[k][i];
                cn[k] = r;
            }
        }
        for (int k = 0; k < CSPR_DOF; ++k) qr->R[k][j] = (k < j) ? A[j][k] : 0.0;
        qr->R[j][j] = alpha;
        qr->r_inv[j] = 1.0 / alpha;
        if (!(fabs(alpha) > tol)) return CSPR_RANK_DEFICIENT;
    }
    return CSPR_OK;
}

cspr_status cspr_qr_wt_factor(const double *W, int m, cspr_qr_wt *qr)
{
    if (m < CSPR_DOF || m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    return (m == CSPR_DOF + 2) ? factor_impl(W, CSPR_DOF + 2, qr) : factor_impl(W, m, qr);
}

/* x <- Q x = H_0 H_1 ... H_5 x (apply the last reflector first). */
static inline __attribute__((always_inline)) void apply_q_m(const cspr_qr_wt *qr, double *x, const int m)
{
    _Pragma("GCC unroll 6")
    for (int j = CSPR_DOF - 1; j >= 0; --j) {
        const double *v = qr->v[j];
        double d = 0.0;
        _Pragma("GCC unroll 16")
        for (int i = j; i < m; ++i) d += v[i] * x[i];
        d *= qr->beta[j];
        _Pragma("GCC unroll 16")
        for (int i = j; i < m; ++i) x[i] -= d * v[i];
    }
}

static void apply_q(const cspr_qr_wt *qr, double *x)
{
    if (qr->m == CSPR_DOF + 2)
        apply_q_m(qr, x, CSPR_DOF + 2);
    else
        apply_q_m(qr, x, qr->m);
}

void cspr_qr_wt_pinv_apply(const cspr_qr_wt *qr, const double g[CSPR_DOF], double *t)
{
    /* W = [R^T 0] Q^T, so the minimum-norm solution is t = Q [y ; 0] with R^T y = g (forward substitution). */
    const int m = qr->m;
    double y[CSPR_MAX_CABLES];
    for (int j = 0; j < CSPR_DOF; ++j) {
        double s = g[j];
        for (int k = 0; k < j; ++k) s -= qr->R[k][j] * y[k];
        y[j] = s * qr->r_inv[j];
    }
    for (int i = CSPR_DOF; i < m; ++i) y[i] = 0.0;
    apply_q(qr, y);
    for (int i = 0; i < m; ++i) t[i] = y[i];
}

/* x = (W^T)+ y for a given m; inlined with m = 8 so that the reflector loops unroll (the same operations in the
 * same order: bit-identical to the generic loop). */
static inline __attribute__((always_inline)) void lstsq_m(const cspr_qr_wt *qr, const double *y, double x[CSPR_DOF],
                                                          const int m)
{
    /* W^T = Q [R ; 0]: x = R^-1 (Q^T y)_{0..5}; Q^T = H_5 ... H_0, so apply H_0 first */
    double z[CSPR_MAX_CABLES];
    for (int i = 0; i < m; ++i) z[i] = y[i];
    _Pragma("GCC unroll 6")
    for (int j = 0; j < CSPR_DOF; ++j) {
        const double *v = qr->v[j];
        double d = 0.0;
        _Pragma("GCC unroll 16")
        for (int i = j; i < m; ++i) d += v[i] * z[i];
        d *= qr->beta[j];
        _Pragma("GCC unroll 16")
        for (int i = j; i < m; ++i) z[i] -= d * v[i];
    }
    for (int j = CSPR_DOF - 1; j >= 0; --j) {
        double s = z[j];
        for (int k = j + 1; k < CSPR_DOF; ++k) s -= qr->R[j][k] * x[k];
        x[j] = s * qr->r_inv[j];
    }
}

void cspr_qr_wt_lstsq(const cspr_qr_wt *qr, const double *y, double x[CSPR_DOF])
{
    if (qr->m == CSPR_DOF + 2)
        lstsq_m(qr, y, x, CSPR_DOF + 2);
    else
        lstsq_m(qr, y, x, qr->m);
}

void cspr_qr_wt_lstsq_seminormal(const cspr_qr_wt *qr, const double *W, const double *y, double x[CSPR_DOF])
{
    /* W W^T = R^T Q^T Q R = R^T R: x = R^-1 R^-T (W y). W y is six independent dot products (the Householder way
     * is six reflectors applied one after the other, each a chain of dependent additions), then two 6 x 6
     * triangular solves with the kept 1 / R_jj. */
    const int m = qr->m;
    double b[CSPR_DOF];
    if (m == CSPR_DOF + 2) {
        _Pragma("GCC unroll 6")
        for (int j = 0; j < CSPR_DOF; ++j) {
            const double *w = W + j * (CSPR_DOF + 2);
            b[j] = ((w[0] * y[0] + w[1] * y[1]) + (w[2] * y[2] + w[3] * y[3])) +
                   ((w[4] * y[4] + w[5] * y[5]) + (w[6] * y[6] + w[7] * y[7]));
        }
    } else {
        for (int j = 0; j < CSPR_DOF; ++j) {
            double s = 0.0;
            for (int i = 0; i < m; ++i) s += W[j * m + i] * y[i];
            b[j] = s;
        }
    }
    double z[CSPR_DOF];
    for (int j = 0; j < CSPR_DOF; ++j) { /* R^T z = b: forward */
        double s = b[j];
        for (int k = 0; k < j; ++k) s -= qr->R[k][j] * z[k];
        z[j] = s * qr->r_inv[j];
    }
    for (int j = CSPR_DOF - 1; j >= 0; --j) { /* R x = z: back */
        double s = z[j];
        for (int k = j + 1; k < CSPR_DOF; ++k) s -= qr->R[j][k] * x[k];
        x[j] = s * qr->r_inv[j];
    }
}

/* The three vectors [y ; 0], e_6, e_7 through Q together: each sees exactly the operations apply_q_m would do on
 * it alone (so the results are bit-identical to pinv_apply + nullspace), but the reflector is loaded once and the
 * three independent dot products overlap in the pipeline. m = 8 only. */
static inline __attribute__((always_inline)) void apply_q3_m8(const cspr_qr_wt *qr, double x[3][CSPR_DOF + 2])
{
    enum { M = CSPR_DOF + 2 };
    _Pragma("GCC unroll 6")
    for (int j = CSPR_DOF - 1; j >= 0; --j) {
        const double *v = qr->v[j];
        double d0 = 0.0, d1 = 0.0, d2 = 0.0;
        _Pragma("GCC unroll 8")
        for (int i = j; i < M; ++i) {
            d0 += v[i] * x[0][i];
            d1 += v[i] * x[1][i];
            d2 += v[i] * x[2][i];
        }
        d0 *= qr->beta[j];
        d1 *= qr->beta[j];
        d2 *= qr->beta[j];
        _Pragma("GCC unroll 8")
        for (int i = j; i < M; ++i) {
            x[0][i] -= d0 * v[i];
            x[1][i] -= d1 * v[i];
            x[2][i] -= d2 * v[i];
        }
    }
}

void cspr_qr_wt_pinv_nullspace(const cspr_qr_wt *qr, const double g[CSPR_DOF], double *t, double *N)
{
    const int m = qr->m;
    if (m != CSPR_DOF + 2) {
        cspr_qr_wt_pinv_apply(qr, g, t);
        cspr_qr_wt_nullspace(qr, N);
        return;
    }
    double x[3][CSPR_DOF + 2] = {{0.0}};
    for (int j = 0; j < CSPR_DOF; ++j) {
        double s = g[j];
        for (int k = 0; k < j; ++k) s -= qr->R[k][j] * x[0][k];
        x[0][j] = s * qr->r_inv[j];
    }
    x[1][CSPR_DOF] = 1.0;
    x[2][CSPR_DOF + 1] = 1.0;
    apply_q3_m8(qr, x);
    for (int i = 0; i < CSPR_DOF + 2; ++i) {
        t[i] = x[0][i];
        N[2 * i] = x[1][i];
        N[2 * i + 1] = x[2][i];
    }
}

void cspr_qr_wt_nullspace(const cspr_qr_wt *qr, double *N)
{
    const int m = qr->m, r = m - CSPR_DOF;
    for (int c = 0; c < r; ++c) {
        double e[CSPR_MAX_CABLES];
        for (int i = 0; i < m; ++i) e[i] = (i == CSPR_DOF + c) ? 1.0 : 0.0;
        apply_q(qr, e);
        for (int i = 0; i < m; ++i) N[i * r + c] = e[i];
    }
}
