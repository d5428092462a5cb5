/* Liu's ray-shooting LP (Sec. 3.2, eqs. 6-7) in a few dimensions: max t'x  s.t.  D x <= 1.
 *
 * A dense active-set (primal simplex in x) method for d <= RAY_LP_MAX_DIM columns.  x = 0 is feasible
 * (the rows are wrenches minus their centroid), so no phase 1 is needed: from x = 0 the ascent direction is
 * t projected onto the null space of the active rows until d rows are active (a vertex); then the usual
 * vertex pivots, leaving the row of most negative multiplier (Bland's rule after a run of degenerate
 * pivots, so it cannot cycle).
 *
 * Loaded with ctypes by closure.py, which checks every answer and falls back to HiGHS (status >= 1):
 *   0  optimal, every multiplier of the final vertex > tie_tol * max multiplier: the optimum is unique
 *   1  optimal, but optimal points may tie (a multiplier within tie_tol of 0, or t in the span of fewer
 *      than d rows): x is optimal, and HiGHS breaks the tie when the search direction is needed
 *   2  unbounded
 *   3  numerical trouble or too many pivots
 */

#include <math.h>
#include <string.h>

#define RAY_LP_MAX_DIM 8

/* LU with partial pivoting of the d x d matrix A (row-major, in place); 0 when singular. */
static int lu_factor(int d, double *A, int *perm)
{
    double scale = 0.0;
    for (int i = 0; i < d * d; ++i)
        scale = fmax(scale, fabs(A[i]));
    for (int i = 0; i < d; ++i)
        perm[i] = i;
    for (int c = 0; c < d; ++c) {
        int p = c;
        for (int r = c + 1; r < d; ++r)
            if (fabs(A[r * d + c]) > fabs(A[p * d + c]))
                p = r;
        if (fabs(A[p * d + c]) <= 1e-13 * scale)
            return 0;
        if (p != c) {
            for (int k = 0; k < d; ++k) {
                double tmp = A[c * d + k];
                A[c * d + k] = A[p * d + k];
                A[p * d + k] = tmp;
            }
            int tmp = perm[c];
            perm[c] = perm[p];
            perm[p] = tmp;
        }
        for (int r = c + 1; r < d; ++r) {
            double f = A[r * d + c] / A[c * d + c];
            A[r * d + c] = f;
            for (int k = c + 1; k < d; ++k)
                A[r * d + k] -= f * A[c * d + k];
        }
    }
    return 1;
}

/* Solve B y = b with B = P^T L U (PB = LU). */
static void lu_solve(int d, const double *LU, const int *perm, const double *b, double *y)
{
    for (int i = 0; i < d; ++i) {
        double s = b[perm[i]];
        for (int k = 0; k < i; ++k)
            s -= LU[i * d + k] * y[k];
        y[i] = s;
    }
    for (int i = d - 1; i >= 0; --i) {
        double s = y[i];
        for (int k = i + 1; k < d; ++k)
            s -= LU[i * d + k] * y[k];
        y[i] = s / LU[i * d + i];
    }
}

/* Solve B^T y = b with B = P^T L U: U^T L^T P y = b. */
static void lu_solve_transposed(int d, const double *LU, const int *perm, const double *b, double *y)
{
    double w[RAY_LP_MAX_DIM];
    for (int i = 0; i < d; ++i) {
        double s = b[i];
        for (int k = 0; k < i; ++k)
            s -= LU[k * d + i] * w[k];
        w[i] = s / LU[i * d + i];
    }
    for (int i = d - 1; i >= 0; --i) {
        double s = w[i];
        for (int k = i + 1; k < d; ++k)
            s -= LU[k * d + i] * w[k];
        w[i] = s;
    }
    for (int i = 0; i < d; ++i)
        y[perm[i]] = w[i];
}

static double dot(int d, const double *a, const double *b)
{
    double s = 0.0;
    for (int k = 0; k < d; ++k)
        s += a[k] * b[k];
    return s;
}

/* Multipliers of t on the k working rows (t = sum_j lambda_j D[active[j]]), by the normal equations. */
static int working_multipliers(int d, int k, const double *D, const int *active, const double *t,
                               double *lambda)
{
    double G[RAY_LP_MAX_DIM * RAY_LP_MAX_DIM], b[RAY_LP_MAX_DIM];
    int perm[RAY_LP_MAX_DIM];
    for (int i = 0; i < k; ++i) {
        const double *ri = D + (size_t)active[i] * d;
        b[i] = dot(d, ri, t);
        for (int j = 0; j < k; ++j)
            G[i * k + j] = dot(d, ri, D + (size_t)active[j] * d);
    }
    if (!lu_factor(k, G, perm))
        return 0;
    lu_solve(k, G, perm, b, lambda);
    return 1;
}

/* v minus its part in the span of the k orthonormal rows of Q, in place. */
static void project_out(int d, int k, const double *Q, double *v)
{
    for (int j = 0; j < k; ++j) {
        double c = dot(d, Q + j * d, v);
        for (int m = 0; m < d; ++m)
            v[m] -= c * Q[j * d + m];
    }
}

/* Q[k] = row made orthonormal to Q[0..k) (a Gram-Schmidt step); 0 if row is in their span, to
 * 1e-12 of scale. */
static int append_orthonormal(int d, int k, const double *row, double scale, double *Q)
{
    double *q = Q + k * d;
    memcpy(q, row, sizeof(double) * d);
    project_out(d, k, Q, q);
    double norm = sqrt(dot(d, q, q));
    if (norm <= 1e-12 * scale)
        return 0;
    for (int m = 0; m < d; ++m)
        q[m] /= norm;
    return 1;
}

/* Q: orthonormal rows spanning the k working rows (Gram-Schmidt); 0 if they are dependent. */
static int orthonormalize(int d, int k, const double *D, const int *active, double *Q)
{
    double row_scale = 0.0;
    for (int j = 0; j < k; ++j)
        for (int m = 0; m < d; ++m)
            row_scale = fmax(row_scale, fabs(D[(size_t)active[j] * d + m]));
    for (int j = 0; j < k; ++j)
        if (!append_orthonormal(d, j, D + (size_t)active[j] * d, row_scale, Q))
            return 0;
    return 1;
}

int ray_lp(int n, int d, const double *D, const double *t, double tie_tol, int max_pivots,
           double *x, double *multipliers, int *active, int *pivots)
{
    double Q[RAY_LP_MAX_DIM * RAY_LP_MAX_DIM]; /* orthonormal rows spanning the active rows (k < d) */
    double LU[RAY_LP_MAX_DIM * RAY_LP_MAX_DIM];
    double p[RAY_LP_MAX_DIM], rhs[RAY_LP_MAX_DIM];
    int perm[RAY_LP_MAX_DIM];
    int k = 0, degenerate_run = 0;
    double row_scale = 0.0;

    *pivots = 0;
    if (d < 1 || d > RAY_LP_MAX_DIM || n < 1)
        return 3;
    for (int i = 0; i < n * d; ++i)
        row_scale = fmax(row_scale, fabs(D[i]));
    if (row_scale == 0.0)
        return 2;
    const double feas_tol = 1e-12, dir_tol = 1e-12 * row_scale;
    memset(x, 0, sizeof(double) * d);

    for (int it = 0; it < max_pivots; ++it) {
        int leave = -1;
        if (k < d) {
            /* ascent direction: t minus its part in the span of the active rows */
            memcpy(p, t, sizeof(double) * d);
            project_out(d, k, Q, p);
            if (sqrt(dot(d, p, p)) <= 1e-12 * sqrt(dot(d, t, t))) {
                /* t is in the span of the k < d working rows: x is optimal if t is in their cone (then
                 * a whole face is optimal: a tie), else the row of most negative multiplier leaves */
                int leave_k = -1;
                if (!working_multipliers(d, k, D, active, t, multipliers))
                    return 3;
                double largest = 0.0, most = 0.0;
                for (int j = 0; j < k; ++j)
                    largest = fmax(largest, fabs(multipliers[j]));
                for (int j = 0; j < k; ++j)
                    if (multipliers[j] < most) {
                        most = multipliers[j];
                        leave_k = j;
                    }
                if (leave_k < 0 || most >= -1e-12 * largest)
                    return 1;
                active[leave_k] = active[--k];
                if (!orthonormalize(d, k, D, active, Q))
                    return 3;
                *pivots += 1;
                continue;
            }
        } else {
            for (int j = 0; j < d; ++j)
                memcpy(LU + j * d, D + (size_t)active[j] * d, sizeof(double) * d);
            if (!lu_factor(d, LU, perm))
                return 3;
            lu_solve_transposed(d, LU, perm, t, multipliers); /* B^T lambda = t */
            double most = 0.0, largest = 0.0;
            for (int j = 0; j < d; ++j) {
                largest = fmax(largest, fabs(multipliers[j]));
                if (degenerate_run > 2 * n) {
                    /* Bland: the negative multiplier of lowest row index */
                    if (multipliers[j] < 0.0 && (leave < 0 || active[j] < active[leave]))
                        leave = j;
                } else if (multipliers[j] < most) {
                    most = multipliers[j];
                    leave = j;
                }
            }
            if (leave >= 0 && multipliers[leave] >= -1e-14 * largest)
                leave = -1; /* negative only by rounding */
            if (leave < 0) {
                double smallest = largest;
                for (int j = 0; j < d; ++j)
                    smallest = fmin(smallest, multipliers[j]);
                return smallest > tie_tol * largest ? 0 : 1;
            }
            memset(rhs, 0, sizeof(rhs));
            rhs[leave] = -1.0;
            lu_solve(d, LU, perm, rhs, p); /* B p = -e_leave: the other rows stay tight */
        }
        /* ratio test over the rows not active */
        int enter = -1;
        double step = INFINITY, enter_rate = 0.0;
        for (int i = 0; i < n; ++i) {
            const double *row = D + (size_t)i * d;
            double rate = dot(d, row, p);
            if (rate <= dir_tol * sqrt(dot(d, p, p)))
                continue;
            int is_active = 0;
            for (int j = 0; j < k; ++j)
                if (active[j] == i) {
                    is_active = 1;
                    break;
                }
            if (is_active)
                continue;
            double slack = fmax(1.0 - dot(d, row, x), 0.0);
            double s = slack / rate;
            if (s < step - feas_tol || (s <= step + feas_tol && rate > enter_rate)) {
                step = s;
                enter = i;
                enter_rate = rate;
            }
        }
        if (enter < 0)
            return 2;
        for (int m = 0; m < d; ++m)
            x[m] += step * p[m];
        degenerate_run = step <= feas_tol ? degenerate_run + 1 : 0;
        *pivots += 1;
        if (k < d) {
            if (!append_orthonormal(d, k, D + (size_t)enter * d, row_scale, Q))
                return 3;
            active[k++] = enter;
        } else {
            active[leave] = enter;
        }
    }
    return 3;
}
