/* The half car's sprung mass (SPEC section 1): heave zc and pitch th (positive = front up) under the
 * two suspension forces, with the nonlinear sin/cos terms of the monolithic model:
 *     M zc'' = F_front + F_rear,    I th'' = (F_front a - F_rear b) cos th
 * Value references: 0 M, 1 I, 2 a, 3 b | inputs 4 F_front, 5 F_rear (N, on the body, upwards positive)
 * | outputs 6 z_front, 7 z_rear, 8 v_front, 9 v_rear, 10 acc_front, 11 acc_rear, 12 zc, 13 theta.
 * Only acc_front and acc_rear feed the force inputs through; the others are functions of the states. */
#define NP 4
#define NU 2
#define NX 4  /* zc, th, zc', th' */
#define NY 8
#define STATE_NAMES {"zc", "theta", "zc_dot", "theta_dot"}
#include <stddef.h>
static int check(const double *p, char *why, size_t n);
static void rhs(const double *p, const double *u, const double *x, double *dx);
static void outputs(const double *p, const double *u, const double *x, double *y);
#include "component.h"

static int check(const double *p, char *why, size_t n) {
    static const char *const names[NP] = {"M", "I", "a", "b"};
    for (int i = 0; i < NP; i++) {
        if (!(p[i] > 0.0)) { snprintf(why, n, "%s = %g must be > 0", names[i], p[i]); return 1; }
    }
    return 0;
}
static void rhs(const double *p, const double *u, const double *x, double *dx) {
    double M = p[0], I = p[1], a = p[2], b = p[3];
    dx[0] = x[2];
    dx[1] = x[3];
    dx[2] = (u[0] + u[1]) / M;
    dx[3] = (u[0] * a - u[1] * b) * cos(x[1]) / I;
}
static void outputs(const double *p, const double *u, const double *x, double *y) {
    double a = p[2], b = p[3], s = sin(x[1]), c = cos(x[1]), dx[NX];
    rhs(p, u, x, dx);
    y[0] = x[0] + a * s;
    y[1] = x[0] - b * s;
    y[2] = x[2] + a * x[3] * c;
    y[3] = x[2] - b * x[3] * c;
    y[4] = dx[2] + a * dx[3];
    y[5] = dx[2] - b * dx[3];
    y[6] = x[0];
    y[7] = x[1];
}
