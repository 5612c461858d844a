/* identify's batched simulation of the velocity dynamics (asvctl.identify._simulate_many), without a residual
 * model: G parameter sets times S segments, L RK4 steps. Arrays are C-ordered: par (G, 9) = m11 m22 m33 d11
 * d22 d33 dq11 dq22 dq33; y0 (G, S, 3) the initial velocities; bias (G, 3, S) each segment's bias force;
 * forces (K, 3, L, 3, S) the thrusts' forces at the RK4 stages (start, middle, end of each step) for K
 * distinct actuator parameter pairs, which (G,) each set's; h (L, S); cur (L, 2, S) or NULL; out (L, 3, G S)
 * the velocities at the start of each step. The arithmetic is the NumPy path's, operation for operation. */
#include <math.h>
#include <stddef.h>

static inline void acc(const double *p, double u, double v, double r, double X, double Y, double N, double cu,
                       double cv, int quadratic, double *du, double *dv, double *dr) {
    double ur = u - cu, vr = v - cv;
    double dx = p[3] * ur, dy = p[4] * vr, dn = p[5] * r;
    if (quadratic) {
        dx = dx + p[6] * fabs(ur) * ur;
        dy = dy + p[7] * fabs(vr) * vr;
        dn = dn + p[8] * fabs(r) * r;
    }
    *du = (X + p[1] * v * r - dx) / p[0];
    *dv = (Y - p[0] * u * r - dy) / p[1];
    *dr = (N - (p[1] * v * ur - p[0] * u * vr) - dn) / p[2];
}

void simulate_many(int L, int G, int S, const double *par, const double *y0, const double *bias,
                   const double *forces, const int *which, const double *h, const double *cur, int quadratic,
                   double *out) {
    const size_t M = (size_t)G * S, LS = (size_t)L * 3 * S;
    for (int g = 0; g < G; g++) {
        const double *p = par + (size_t)g * 9, *bg = bias + (size_t)g * 3 * S;
        const double *f0 = forces + (size_t)which[g] * 3 * LS, *f1 = f0 + LS, *f2 = f1 + LS;
        for (int s = 0; s < S; s++) {
            const double *y = y0 + ((size_t)g * S + s) * 3;
            double u = y[0], v = y[1], r = y[2];
            const double bx = bg[s], by = bg[S + s], bn = bg[2 * S + s];
            for (int k = 0; k < L; k++) {
                size_t o = (size_t)k * 3 * M + (size_t)g * S + s, b = (size_t)k * 3 * S + s;
                out[o] = u;
                out[o + M] = v;
                out[o + 2 * M] = r;
                double cu = 0, cv = 0;
                if (cur) {
                    cu = cur[(size_t)k * 2 * S + s];
                    cv = cur[(size_t)k * 2 * S + S + s];
                }
                double hk = h[(size_t)k * S + s], h2 = 0.5 * hk;
                double X0 = f0[b] + bx, Y0 = f0[b + S] + by, N0 = f0[b + 2 * S] + bn;
                double X1 = f1[b] + bx, Y1 = f1[b + S] + by, N1 = f1[b + 2 * S] + bn;
                double X2 = f2[b] + bx, Y2 = f2[b + S] + by, N2 = f2[b + 2 * S] + bn;
                double a1, b1, c1, a2, b2, c2, a3, b3, c3, a4, b4, c4;
                acc(p, u, v, r, X0, Y0, N0, cu, cv, quadratic, &a1, &b1, &c1);
                acc(p, u + h2 * a1, v + h2 * b1, r + h2 * c1, X1, Y1, N1, cu, cv, quadratic, &a2, &b2, &c2);
                acc(p, u + h2 * a2, v + h2 * b2, r + h2 * c2, X1, Y1, N1, cu, cv, quadratic, &a3, &b3, &c3);
                acc(p, u + hk * a3, v + hk * b3, r + hk * c3, X2, Y2, N2, cu, cv, quadratic, &a4, &b4, &c4);
                double h6 = hk / 6.0;
                u = u + h6 * (a1 + 2.0 * (a2 + a3) + a4);
                v = v + h6 * (b1 + 2.0 * (b2 + b3) + b4);
                r = r + h6 * (c1 + 2.0 * (c2 + c3) + c4);
            }
        }
    }
}
