/* The NMPC's prepared QP, solved by a Riccati recursion inside a primal-dual active-set loop (docs/nmpc.md).
 *
 *   min  sum_k 1/2 z_k' H_k z_k + g_k' z_k + 1/2 x_N' HN x_N + gN' x_N,   z_k = (x_k, u_k)
 *   s.t. x_{k+1} = A_k x_k + B_k u_k + c_k,   x_0 = e,   lb_k <= u_k <= ub_k
 *
 * Matrices are column-major (as CasADi lays them out): A_k is nx x nx at A + k nx nx, B_k nx x nu,
 * H_k (nx + nu) x (nx + nu). ``active`` holds one flag per input: -1 at its lower bound, +1 at its upper,
 * 0 free. For a fixed active set the QP is an equality-constrained LQ problem: the backward recursion gives
 * u_k = K_k x_k + k_k and the value function's (P_k, p_k); the forward pass gives the trajectory and, for
 * each input, the gradient of the Lagrangian mu = Quu u + Qux x + qu (0 when free, the bound's multiplier
 * when fixed). The active set is then corrected (a bound violated: fixed; a multiplier of the wrong sign:
 * freed) until it no longer changes, which is the QP's exact solution (Hintermueller, Ito & Kunisch 2003).
 *
 * The feedback phase of the real-time iteration calls ``rti_solve`` with ``factorized = 1``: the backward
 * recursion of the preparation (same matrices, same active set) is reused, so when the new initial
 * deviation ``e`` leaves the active set unchanged, one forward pass of O(N nx (nx + nu)) is the whole solve.
 */
#include <math.h>
#include <string.h>

#define MAXX 32
#define MAXU 8
#define TOL 1e-9

typedef struct {
    int N, nx, nu;
    const double *A, *B, *c, *H, *g, *HN, *gN, *lb, *ub;
    double *K, *k, *P, *p, *Quu, *Qux, *qu;
} lq;

/* solve the nf x nf SPD system M X = R (R: nf x m, column-major, overwritten) by Cholesky; 0 if M is not SPD */
static int chol_solve(double *M, int nf, double *R, int m) {
    for (int j = 0; j < nf; j++) {
        double s = M[j + j * nf];
        for (int l = 0; l < j; l++) s -= M[j + l * nf] * M[j + l * nf];
        if (!(s > 0)) return 0;
        s = sqrt(s);
        M[j + j * nf] = s;
        for (int i = j + 1; i < nf; i++) {
            double t = M[i + j * nf];
            for (int l = 0; l < j; l++) t -= M[i + l * nf] * M[j + l * nf];
            M[i + j * nf] = t / s;
        }
    }
    for (int col = 0; col < m; col++) {
        double *r = R + col * nf;
        for (int i = 0; i < nf; i++) {
            double t = r[i];
            for (int l = 0; l < i; l++) t -= M[i + l * nf] * r[l];
            r[i] = t / M[i + i * nf];
        }
        for (int i = nf - 1; i >= 0; i--) {
            double t = r[i];
            for (int l = i + 1; l < nf; l++) t -= M[l + i * nf] * r[l];
            r[i] = t / M[i + i * nf];
        }
    }
    return 1;
}

/* out = P M for the nx x nx P and the nx x m M (column-major), skipping M's zeros (A and B are sparse) */
static void left_mul(const double *P, const double *M, int nx, int m, double *out) {
    for (int j = 0; j < m; j++) {
        double *col = out + j * nx;
        for (int i = 0; i < nx; i++) col[i] = 0;
        for (int l = 0; l < nx; l++) {
            double a = M[l + j * nx];
            if (a == 0) continue;
            const double *pc = P + l * nx;
            for (int i = 0; i < nx; i++) col[i] += pc[i] * a;
        }
    }
}

/* the backward recursion for the active set ``active``; 0 if a reduced Hessian is not positive definite */
static int backward(const lq *q, const int *active) {
    const int nx = q->nx, nu = q->nu, nz = nx + nu;
    double PA[MAXX * MAXX], PB[MAXX * MAXU], v[MAXX], Qxx[MAXX * MAXX], qx[MAXX], T[MAXU * MAXX];
    double M[MAXU * MAXU], R[MAXU * (MAXX + 1)], b[MAXU];
    int fr[MAXU];
    memcpy(q->P + q->N * nx * nx, q->HN, sizeof(double) * nx * nx);
    memcpy(q->p + q->N * nx, q->gN, sizeof(double) * nx);
    for (int k = q->N - 1; k >= 0; k--) {
        const double *A = q->A + k * nx * nx, *B = q->B + k * nx * nu, *c = q->c + k * nx;
        const double *H = q->H + k * nz * nz, *g = q->g + k * nz;
        const double *P1 = q->P + (k + 1) * nx * nx, *p1 = q->p + (k + 1) * nx;
        double *Quu = q->Quu + k * nu * nu, *Qux = q->Qux + k * nu * nx, *qu = q->qu + k * nu;
        double *K = q->K + k * nu * nx, *kk = q->k + k * nu, *P = q->P + k * nx * nx, *p = q->p + k * nx;
        const double *lb = q->lb + k * nu, *ub = q->ub + k * nu;
        const int *act = active + k * nu;
        /* PA = P1 A, PB = P1 B, v = P1 c + p1 (P1 symmetric) */
        left_mul(P1, A, nx, nx, PA);
        left_mul(P1, B, nx, nu, PB);
        for (int i = 0; i < nx; i++) v[i] = p1[i];
        for (int l = 0; l < nx; l++) {
            double a = c[l];
            const double *pc = P1 + l * nx;
            for (int i = 0; i < nx; i++) v[i] += pc[i] * a;
        }
        /* Qxx = Hxx + A' PA, Qux = Hux + B' PA, Quu = Huu + B' PB, qx = gx + A' v, qu = gu + B' v */
        for (int j = 0; j < nx; j++) {
            for (int i = 0; i <= j; i++) {
                double s = H[i + j * nz];
                const double *ai = A + i * nx, *pj = PA + j * nx;
                for (int l = 0; l < nx; l++) s += ai[l] * pj[l];
                Qxx[i + j * nx] = s;
                Qxx[j + i * nx] = s;
            }
            for (int i = 0; i < nu; i++) {
                double s = H[nx + i + j * nz];
                const double *bi = B + i * nx, *pj = PA + j * nx;
                for (int l = 0; l < nx; l++) s += bi[l] * pj[l];
                Qux[i + j * nu] = s;
            }
            double s = g[j];
            const double *aj = A + j * nx;
            for (int l = 0; l < nx; l++) s += aj[l] * v[l];
            qx[j] = s;
        }
        for (int j = 0; j < nu; j++) {
            for (int i = 0; i < nu; i++) {
                double s = H[nx + i + (nx + j) * nz];
                const double *bi = B + i * nx, *pj = PB + j * nx;
                for (int l = 0; l < nx; l++) s += bi[l] * pj[l];
                Quu[i + j * nu] = s;
            }
            double s = g[nx + j];
            const double *bj = B + j * nx;
            for (int l = 0; l < nx; l++) s += bj[l] * v[l];
            qu[j] = s;
        }
        /* the fixed inputs at their bounds, the free ones from the reduced system */
        int nf = 0;
        for (int i = 0; i < nu; i++) {
            b[i] = act[i] < 0 ? lb[i] : (act[i] > 0 ? ub[i] : 0);
            if (!act[i]) fr[nf++] = i;
        }
        /* a reduced Hessian that is singular (no thrust, rate or L1 weight: the QP's solution is then not
         * unique) is regularised by 1e-8 of its largest diagonal entry and tried again */
        double dmax = 0;
        for (int i = 0; i < nu; i++) dmax = fmax(dmax, Quu[i + i * nu]);
        int solved = nf == 0;
        for (int attempt = 0; attempt < 2 && !solved; attempt++) {
            double reg = attempt ? 1e-8 * (1 + dmax) : 1e-12;
            for (int a = 0; a < nf; a++) {
                for (int bb = 0; bb < nf; bb++) M[a + bb * nf] = Quu[fr[a] + fr[bb] * nu];
                M[a + a * nf] += reg;
                for (int j = 0; j < nx; j++) R[a + j * nf] = -Qux[fr[a] + j * nu];
                double s = -qu[fr[a]];
                for (int i = 0; i < nu; i++)
                    if (act[i]) s -= Quu[fr[a] + i * nu] * b[i];
                R[a + nx * nf] = s;
            }
            solved = chol_solve(M, nf, R, nx + 1);
        }
        if (!solved) return 0;
        for (int i = 0; i < nu; i++) {
            kk[i] = b[i];
            for (int j = 0; j < nx; j++) K[i + j * nu] = 0;
        }
        for (int a = 0; a < nf; a++) {
            kk[fr[a]] = R[a + nx * nf];
            for (int j = 0; j < nx; j++) K[fr[a] + j * nu] = R[a + j * nf];
        }
        /* P = Qxx + K' (Quu K + Qux) + Qux' K,  p = qx + K' (Quu k + qu) + Qux' k */
        for (int j = 0; j < nx; j++)
            for (int i = 0; i < nu; i++) {
                double s = Qux[i + j * nu];
                for (int l = 0; l < nu; l++) s += Quu[i + l * nu] * K[l + j * nu];
                T[i + j * nu] = s;
            }
        double w[MAXU];
        for (int i = 0; i < nu; i++) {
            double s = qu[i];
            for (int l = 0; l < nu; l++) s += Quu[i + l * nu] * kk[l];
            w[i] = s;
        }
        for (int j = 0; j < nx; j++) {
            for (int i = 0; i <= j; i++) {
                double s = Qxx[i + j * nx];
                for (int l = 0; l < nu; l++) s += K[l + i * nu] * T[l + j * nu] + Qux[l + i * nu] * K[l + j * nu];
                P[i + j * nx] = s;
            }
            double s = qx[j];
            for (int l = 0; l < nu; l++) s += K[l + j * nu] * w[l] + Qux[l + j * nu] * kk[l];
            p[j] = s;
        }
        for (int j = 0; j < nx; j++)  /* the lower triangle mirrors the upper (the expression is symmetric) */
            for (int i = j + 1; i < nx; i++) P[i + j * nx] = P[j + i * nx];
    }
    return 1;
}

/* the forward pass from x_0 = e; returns how many flags the active-set rule changes (0: solved) */
static int forward(const lq *q, const double *e, int *active, double *x, double *u, double *mu) {
    const int nx = q->nx, nu = q->nu;
    int changed = 0;
    memcpy(x, e, sizeof(double) * nx);
    for (int k = 0; k < q->N; k++) {
        const double *A = q->A + k * nx * nx, *B = q->B + k * nx * nu, *c = q->c + k * nx;
        const double *K = q->K + k * nu * nx, *kk = q->k + k * nu;
        const double *Quu = q->Quu + k * nu * nu, *Qux = q->Qux + k * nu * nx, *qu = q->qu + k * nu;
        const double *xk = x + k * nx, *lb = q->lb + k * nu, *ub = q->ub + k * nu;
        double *uk = u + k * nu, *xn = x + (k + 1) * nx, *m = mu + k * nu;
        int *act = active + k * nu;
        for (int i = 0; i < nu; i++) {
            double s = kk[i];
            for (int j = 0; j < nx; j++) s += K[i + j * nu] * xk[j];
            uk[i] = s;
        }
        for (int i = 0; i < nu; i++) {
            double s = qu[i];
            for (int j = 0; j < nx; j++) s += Qux[i + j * nu] * xk[j];
            for (int l = 0; l < nu; l++) s += Quu[i + l * nu] * uk[l];
            m[i] = act[i] ? s : 0;
        }
        for (int i = 0; i < nx; i++) xn[i] = c[i];
        for (int j = 0; j < nx; j++) {
            double a = xk[j];
            const double *col = A + j * nx;
            for (int i = 0; i < nx; i++) xn[i] += col[i] * a;
        }
        for (int j = 0; j < nu; j++) {
            double a = uk[j];
            const double *col = B + j * nx;
            for (int i = 0; i < nx; i++) xn[i] += col[i] * a;
        }
        for (int i = 0; i < nu; i++) {
            int flag = act[i];
            double scale = TOL * (1 + fabs(ub[i] - lb[i]));
            if (flag == 0) {
                if (uk[i] < lb[i] - scale) flag = -1;
                else if (uk[i] > ub[i] + scale) flag = 1;
            } else if (flag < 0 ? m[i] < -TOL : m[i] > TOL) {
                flag = 0;
            }
            if (flag != act[i]) {
                act[i] = flag;
                changed++;
            }
        }
    }
    return changed;
}

/* Solve the QP above. ``work`` holds K, k, P, p, Quu, Qux, qu (rti_work_size doubles); with ``factorized``
 * the backward recursion already in ``work`` (for these matrices and this ``active``) is used first.
 * Writes x ((N + 1) nx), u (N nu) and mu (N nu); returns the iterations taken (>= 1), or -iterations when
 * the active set still changed after ``max_iter`` (x, u are then the last iterate's), or 0 when a reduced
 * Hessian was not positive definite. */
int rti_solve(int N, int nx, int nu, const double *A, const double *B, const double *c, const double *H,
              const double *g, const double *HN, const double *gN, const double *lb, const double *ub,
              const double *e, int *active, double *work, double *x, double *u, double *mu, int max_iter,
              int factorized) {
    if (nx > MAXX || nu > MAXU) return 0;
    lq q = {N, nx, nu, A, B, c, H, g, HN, gN, lb, ub};
    q.K = work;
    q.k = q.K + N * nu * nx;
    q.P = q.k + N * nu;
    q.p = q.P + (N + 1) * nx * nx;
    q.Quu = q.p + (N + 1) * nx;
    q.Qux = q.Quu + N * nu * nu;
    q.qu = q.Qux + N * nu * nx;
    for (int it = 1; it <= max_iter; it++) {
        if (!(it == 1 && factorized) && !backward(&q, active)) return 0;
        if (!forward(&q, e, active, x, u, mu)) return it;
    }
    return -max_iter;
}

int rti_work_size(int N, int nx, int nu) {
    return N * nu * nx + N * nu + (N + 1) * nx * nx + (N + 1) * nx + N * nu * nu + N * nu * nx + N * nu;
}
