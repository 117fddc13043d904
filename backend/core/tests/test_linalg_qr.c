/* The QR of W^T (linalg_qr.c): the least-squares solve by the semi-normal equations, which the controller uses for
 * its joint-error mapping, against the Householder solve, and both against the normal-equation residual
 * condition W (W^T x - y) = 0; on CoGiRo's W over its workspace and on random W with cond up to ~1e4. */
#include <math.h>

#include "linalg_qr.h"
#include "test_support.h"

/* ||W (W^T x - y)||: zero at the least-squares solution */
static double normal_residual(const double *W, int m, const double *x, const double *y)
{
    double r[CSPR_MAX_CABLES], n = 0.0;
    for (int i = 0; i < m; ++i) {
        double s = -y[i];
        for (int j = 0; j < CSPR_DOF; ++j) s += W[j * m + i] * x[j];
        r[i] = s;
    }
    for (int j = 0; j < CSPR_DOF; ++j) {
        double s = 0.0;
        for (int i = 0; i < m; ++i) s += W[j * m + i] * r[i];
        n = fmax(n, fabs(s));
    }
    return n;
}

static double max_abs(const double *x, int n)
{
    double a = 0.0;
    for (int i = 0; i < n; ++i) a = fmax(a, fabs(x[i]));
    return a;
}

static void check_one(const double *W, int m, const double *y, double tol_rel, const char *what, int k)
{
    cspr_qr_wt qr;
    CHECK(cspr_qr_wt_factor(W, m, &qr) == CSPR_OK, "%s %d: factor", what, k);
    double xh[CSPR_DOF], xs[CSPR_DOF], d[CSPR_DOF];
    cspr_qr_wt_lstsq(&qr, y, xh);
    cspr_qr_wt_lstsq_seminormal(&qr, W, y, xs);
    for (int j = 0; j < CSPR_DOF; ++j) d[j] = xs[j] - xh[j];
    const double scale = max_abs(xh, CSPR_DOF);
    CHECK(max_abs(d, CSPR_DOF) <= tol_rel * scale, "%s %d: semi-normal %.3g from Householder (|x| %.3g)", what, k,
          max_abs(d, CSPR_DOF), scale);
    /* both are least-squares solutions: the normal equations' residual is rounding, relative to |W|^2 |x| + |W| |y| */
    const double wmax = max_abs(W, CSPR_DOF * m), ref = wmax * wmax * scale * m + wmax * max_abs(y, m) * m;
    CHECK(normal_residual(W, m, xs, y) <= 1e-9 * ref, "%s %d: semi-normal residual %.3g", what, k,
          normal_residual(W, m, xs, y));
    CHECK(normal_residual(W, m, xh, y) <= 1e-9 * ref, "%s %d: Householder residual %.3g", what, k,
          normal_residual(W, m, xh, y));
}

int main(void)
{
    /* CoGiRo's W over the workspace (+-5 m x +-3.5 m x 0.5..4 m, +-0.3 rad), y a joint error of a few mm */
    double a[8][3], b[8][3], W[6 * CSPR_MAX_CABLES], y[CSPR_MAX_CABLES];
    memcpy(a, COGIRO_A, sizeof a);
    memcpy(b, COGIRO_B, sizeof b);
    for (int k = 0; k < 2000; ++k) {
        const double x[6] = {uniform(-5, 5), uniform(-3.5, 3.5), uniform(0.5, 4), uniform(-0.3, 0.3),
                             uniform(-0.3, 0.3), uniform(-0.3, 0.3)};
        if (cspr_wrench_matrix(&a[0][0], &b[0][0], 8, x, W, NULL) != CSPR_OK) continue;
        for (int i = 0; i < 8; ++i) y[i] = uniform(-5e-3, 5e-3); /* [m] */
        check_one(W, 8, y, 1e-13, "cogiro", k); /* measured: < 1e-14 */
    }
    /* random W, m = 8 and m = 12, columns scaled so that cond(W) reaches ~1e4 */
    for (int k = 0; k < 2000; ++k) {
        const int m = (k % 2) ? 8 : 12;
        const double spread = pow(10.0, uniform(0.0, 4.0));
        for (int j = 0; j < CSPR_DOF; ++j) {
            const double rs = pow(spread, -(double)j / (CSPR_DOF - 1)); /* rows 1 .. 1/spread */
            for (int i = 0; i < m; ++i) W[j * m + i] = rs * uniform(-1, 1);
        }
        for (int i = 0; i < m; ++i) y[i] = uniform(-1, 1);
        /* cond^2 eps: up to 1e8 x 2e-16 at the far end */
        check_one(W, m, y, 1e-8, "random", k); /* measured: < 1e-10 */
    }
    return test_summary();
}
