/* Anchor for `fpic bench thermal` (issue 7): a plain C Douglas ADI on 128^3.
 *
 * What it does, per step (theta = 1/2, dt = 0.01 s, dx = 0.25 mm, insulated box):
 *   (C - theta dt A_x) D1 = dt A T^n,  (C - theta dt A_y) D2 = C D1,
 *   (C - theta dt A_z) D3 = C D2,      T^{n+1} = T^n + D3
 * (Douglas & Gunn, Numer. Math. 6 (1964) 428, delta form), A the 7-point conductance
 * operator with harmonic-mean face conductances G_f = 2 k_L k_R / (k_L + k_R) / dx^2,
 * computed every step from the per-cell k. Assumed "constant property": k and
 * C = rho cp are per-cell arrays fixed in time (k = 2879.69 T0^-0.528 W/m/K of the
 * initial field, graphite fit of METHOD.md section 6; C = 1830 * 711.6 J/m^3/K), so the
 * anchor has no k(T), Cp(T) evaluation, no Picard iterate and no radiative surface,
 * which fpic's bench has.
 *
 * Layout i + N (j + N k). Thomas algorithm per line, lines interleaved:
 *   pass 0 (parallel over k):  z face conductances into a 3D array;
 *   pass 1 (parallel over z planes): per plane the x and y faces, the right-hand side,
 *          the x sweep (8 rows' lines interleaved, stride-N access inside the plane,
 *          plane buffers ~0.5 MB), the y sweep (recurrence over j, vector over i,
 *          contiguous), C D2 stored;
 *   pass 2 (parallel over y rows): the z sweep (recurrence over k, vector over i,
 *          contiguous), T += D3.
 * One division per cell per sweep (1/(b - a c')) plus one per face (harmonic mean).
 * Output: cell_sweeps_per_s = 3 N^3 steps / wall time (the figure of `fpic bench
 * thermal`), the same per CPU-second, and heat_rel_drift, the relative change of
 * sum C T (round-off in the constant-property mode: the scheme conserves heat).
 *
 * Build: gcc -O3 -march=native -fopenmp adi_anchor.c -o adi_anchor -lm
 * Run:   OMP_NUM_THREADS=1 ./adi_anchor [steps] [kt]   (prints one JSON line)
 * With `kt`: k and rho cp per cell from tables at T^n every step (one extra pass: a
 * linearised k(T) step without chord Cp, Picard or energy bookkeeping).
 */
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define N 128
#define NN (N * N)
#define XB 8 /* rows interleaved in the x sweep */

static double *T, *K, *C, *GZ, *D;
static const double dx = 0.25e-3, dt = 0.01, th = 0.5;
static double inv_dx2;

static inline size_t id(int i, int j, int k) { return (size_t)i + (size_t)N * ((size_t)j + (size_t)N * k); }
/* harmonic face conductance per volume (all k > 0 here, no vacuum) */
static inline double harm(double a, double b) { return 2.0 * a * b / (a + b) * inv_dx2; }

static double wall(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
static double cpu(void) { struct timespec t; clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }

/* k(T), cp(T) as fpic samples them: 67 uniform knots on 200-3500 K, piecewise linear,
 * clamped (graphite: k = 2879.69 T^-0.528; cp of Butland & Maddison 1973) */
#define NK 67
static double kt_v[NK], kt_s[NK], cp_v[NK], cp_s[NK];
static const double t_lo = 200.0, t_hi = 3500.0, t_h = (3500.0 - 200.0) / (NK - 1);
static double cp_bm(double t) {
    return 4184.0 * (0.54212 - 2.42667e-6 * t - 90.2725 / t - 43449.3 / (t * t) + 1.59309e7 / (t * t * t) - 1.43688e9 / (t * t * t * t));
}
static void tables(void) {
    for (int i = 0; i < NK; i++) { double t = t_lo + i * t_h; kt_v[i] = 2879.69 * pow(t, -0.528); cp_v[i] = cp_bm(t); }
    for (int i = 0; i < NK - 1; i++) { kt_s[i] = (kt_v[i + 1] - kt_v[i]) / t_h; cp_s[i] = (cp_v[i + 1] - cp_v[i]) / t_h; }
    kt_s[NK - 1] = cp_s[NK - 1] = 0.0;
}
static inline double lookup(const double *v, const double *s, double x) {
    double xc = x < t_lo ? t_lo : (x > t_hi ? t_hi : x);
    int i = (int)((xc - t_lo) * (1.0 / t_h));
    if (i > NK - 2) i = NK - 2;
    return v[i] + s[i] * (xc - (t_lo + i * t_h));
}
static int kt_mode = 0; /* 1: k(T^n) and rho cp(T^n) by table lookup every step (a linearised k(T) step) */

static void step(void) {
    const double tdt = th * dt;
    if (kt_mode) {
#pragma omp parallel for schedule(static)
        for (int k = 0; k < N; k++)
            for (int c = k * NN; c < (k + 1) * NN; c++) {
                K[c] = lookup(kt_v, kt_s, T[c]);
                C[c] = 1830.0 * lookup(cp_v, cp_s, T[c]);
            }
    }
    /* pass 0: z faces, GZ[c] between k and k+1 (0 on the top plane: insulated) */
#pragma omp parallel for schedule(static)
    for (int k = 0; k < N; k++) {
        double *g = GZ + (size_t)k * NN;
        if (k == N - 1) { memset(g, 0, NN * sizeof(double)); continue; }
        const double *ka = K + (size_t)k * NN, *kb = ka + NN;
        for (int c = 0; c < NN; c++) g[c] = harm(ka[c], kb[c]);
    }
    /* pass 1: per z plane, rhs + x sweep + y sweep */
#pragma omp parallel
    {
        double *gx = aligned_alloc(64, NN * sizeof(double));
        double *gy = aligned_alloc(64, NN * sizeof(double));
        double *r = aligned_alloc(64, NN * sizeof(double));
        double *cp = aligned_alloc(64, NN * sizeof(double));
#pragma omp for schedule(static)
        for (int k = 0; k < N; k++) {
            const size_t o = (size_t)k * NN;
            const double *t = T + o, *kp = K + o, *cc = C + o;
            const double *gzu = GZ + o, *gzd = k > 0 ? GZ + o - NN : NULL;
            /* x and y faces of the plane (face i|i+1 at gx[c], j|j+1 at gy[c]; 0 at the box) */
            for (int j = 0; j < N; j++) {
                const double *kr = kp + j * N;
                double *gxr = gx + j * N, *gyr = gy + j * N;
                for (int i = 0; i < N - 1; i++) gxr[i] = harm(kr[i], kr[i + 1]);
                gxr[N - 1] = 0.0;
                if (j < N - 1)
                    for (int i = 0; i < N; i++) gyr[i] = harm(kr[i], kr[i + N]);
                else
                    for (int i = 0; i < N; i++) gyr[i] = 0.0;
            }
            /* right-hand side dt A T^n */
            for (int j = 0; j < N; j++)
                for (int i = 0; i < N; i++) {
                    const int c = j * N + i;
                    double f = 0.0;
                    if (i > 0) f += gx[c - 1] * (t[c - 1] - t[c]);
                    if (i < N - 1) f += gx[c] * (t[c + 1] - t[c]);
                    if (j > 0) f += gy[c - N] * (t[c - N] - t[c]);
                    if (j < N - 1) f += gy[c] * (t[c + N] - t[c]);
                    if (k > 0) f += gzd[c] * (t[c - NN] - t[c]);
                    if (k < N - 1) f += gzu[c] * (t[c + NN] - t[c]);
                    r[c] = dt * f;
                }
            /* x sweep: XB rows' lines interleaved (inner loop over rows) */
            for (int j0 = 0; j0 < N; j0 += XB) {
                for (int i = 0; i < N; i++)
                    for (int jj = 0; jj < XB; jj++) {
                        const int c = (j0 + jj) * N + i;
                        const double glo = i > 0 ? gx[c - 1] : 0.0, ghi = gx[c];
                        const double a = -tdt * glo, b = cc[c] + tdt * (glo + ghi);
                        const double cpp = i > 0 ? cp[c - 1] : 0.0, dp = i > 0 ? r[c - 1] : 0.0;
                        const double m = 1.0 / (b - a * cpp);
                        cp[c] = -tdt * ghi * m;
                        r[c] = (r[c] - a * dp) * m;
                    }
                for (int i = N - 2; i >= 0; i--)
                    for (int jj = 0; jj < XB; jj++) {
                        const int c = (j0 + jj) * N + i;
                        r[c] -= cp[c] * r[c + 1];
                    }
            }
            /* y sweep: recurrence over j, vector over i (contiguous); rhs C D1 */
            for (int j = 0; j < N; j++) {
                const int c0 = j * N;
                for (int i = 0; i < N; i++) {
                    const int c = c0 + i;
                    const double glo = j > 0 ? gy[c - N] : 0.0, ghi = gy[c];
                    const double a = -tdt * glo, b = cc[c] + tdt * (glo + ghi);
                    const double cpp = j > 0 ? cp[c - N] : 0.0, dp = j > 0 ? r[c - N] : 0.0;
                    const double m = 1.0 / (b - a * cpp);
                    cp[c] = -tdt * ghi * m;
                    r[c] = (cc[c] * r[c] - a * dp) * m;
                }
            }
            for (int j = N - 2; j >= 0; j--)
                for (int i = 0; i < N; i++) r[j * N + i] -= cp[j * N + i] * r[(j + 1) * N + i];
            /* store C D2, the z sweep's right-hand side */
            double *d = D + o;
            for (int c = 0; c < NN; c++) d[c] = cc[c] * r[c];
        }
        free(gx); free(gy); free(r); free(cp);
    }
    /* pass 2: per y row j, the z sweep (recurrence over k, vector over i), T += D3 */
#pragma omp parallel
    {
        double *cp = aligned_alloc(64, NN * sizeof(double)); /* (k, i) of this row */
#pragma omp for schedule(static)
        for (int j = 0; j < N; j++) {
            for (int k = 0; k < N; k++) {
                const size_t o = id(0, j, k);
                const double *gzu = GZ + o, *gzd = GZ + o - NN, *cc = C + o;
                double *d = D + o, *cpk = cp + k * N, *cpm = cp + (k - 1) * N;
                for (int i = 0; i < N; i++) {
                    const double glo = k > 0 ? gzd[i] : 0.0, ghi = gzu[i];
                    const double a = -tdt * glo, b = cc[i] + tdt * (glo + ghi);
                    const double cpp = k > 0 ? cpm[i] : 0.0, dp = k > 0 ? d[i - NN] : 0.0;
                    const double m = 1.0 / (b - a * cpp);
                    cpk[i] = -tdt * ghi * m;
                    d[i] = (d[i] - a * dp) * m;
                }
            }
            {
                const size_t o = id(0, j, N - 1);
                for (int i = 0; i < N; i++) T[o + i] += D[o + i];
            }
            for (int k = N - 2; k >= 0; k--) {
                const size_t o = id(0, j, k);
                double *d = D + o, *t = T + o;
                const double *cpk = cp + k * N;
                for (int i = 0; i < N; i++) {
                    d[i] -= cpk[i] * d[i + NN];
                    t[i] += d[i];
                }
            }
        }
        free(cp);
    }
}

int main(int argc, char **argv) {
    const int steps = argc > 1 ? atoi(argv[1]) : 10;
    kt_mode = argc > 2 && strcmp(argv[2], "kt") == 0;
    tables();
    const size_t cells = (size_t)N * NN, bytes = cells * sizeof(double);
    inv_dx2 = 1.0 / (dx * dx);
    T = aligned_alloc(64, bytes); K = aligned_alloc(64, bytes); C = aligned_alloc(64, bytes);
    GZ = aligned_alloc(64, bytes); D = aligned_alloc(64, bytes);
    const double c0 = 0.5 * N * dx;
#pragma omp parallel for schedule(static)
    for (int k = 0; k < N; k++) /* first touch by the thread that works on the plane */
        for (int j = 0; j < N; j++)
            for (int i = 0; i < N; i++) {
                const size_t c = id(i, j, k);
                const double x = (i + 0.5) * dx - c0, y = (j + 0.5) * dx - c0;
                T[c] = 300.0 + 1200.0 * exp(-(x * x + y * y) / (2.0 * 2e-3 * 2e-3));
                K[c] = 2879.69 * pow(T[c], -0.528);
                C[c] = 1830.0 * 711.6;
                GZ[c] = 0.0; D[c] = 0.0;
            }
    double e0 = 0.0, tmax0 = 0.0;
    for (size_t c = 0; c < cells; c++) { e0 += C[c] * T[c]; if (T[c] > tmax0) tmax0 = T[c]; }
    step(); /* warm-up */
    const double w0 = wall(), u0 = cpu();
    for (int s = 0; s < steps; s++) step();
    const double w = wall() - w0, u = cpu() - u0;
    double e1 = 0.0, tmax = 0.0;
    for (size_t c = 0; c < cells; c++) { e1 += C[c] * T[c]; if (T[c] > tmax) tmax = T[c]; }
    char drift[32] = "null";
    if (!kt_mode) snprintf(drift, sizeof drift, "%.3e", (e1 - e0) / e0);
    printf("{\"benchmark\":\"adi-anchor-c-128%s\",\"threads\":%d,\"cells\":%zu,\"cell_sweeps_per_s\":%.6e,"
           "\"cell_sweeps_per_cpu_s\":%.6e,\"seconds_per_step\":%.6f,\"cpu_seconds_per_step\":%.6f,"
           "\"t_max0\":%.3f,\"t_max\":%.6f,\"heat_rel_drift\":%s}\n", /* sum C T: conserved in the const mode only */
           kt_mode ? "-kT" : "", omp_get_max_threads(), cells, 3.0 * cells * steps / w, 3.0 * cells * steps / u, w / steps, u / steps,
           tmax0, tmax, drift);
    return 0;
}
