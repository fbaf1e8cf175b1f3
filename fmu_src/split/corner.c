/* One corner of the half car (SPEC section 1): the unsprung mass m on its tyre k_tyre, under the
 * suspension spring k_spring and damper between it and the body's attachment point:
 *     force = k_spring (z - z_body) + c (z' - v_body)   (on the body, upwards positive)
 *     m z'' = -k_tyre (z - z_road) - force
 * c is the parameter `damping`; compiled with -DSEMI_ACTIVE (corner_sa.fmu) it is the input c_command
 * clipped to [c_min, c_max].
 * Passive value references: 0 k_spring, 1 damping, 2 k_tyre, 3 m_unsprung, 4 static_load
 *   | inputs 5 z_body, 6 v_body, 7 z_road | outputs 8 force, 9 deflection, 10 tyre_deflection,
 *   11 tyre_load, 12 z, 13 z_dot.
 * Semi-active: 0 k_spring, 1 c_min, 2 c_max, 3 k_tyre, 4 m_unsprung, 5 static_load
 *   | inputs 6 z_body, 7 v_body, 8 z_road, 9 c_command | outputs 10 force, 11 deflection,
 *   12 tyre_deflection, 13 tyre_load, 14 z, 15 z_dot, 16 damping (the delivered coefficient).
 * force feeds z_body, v_body (and c_command) through, deflection z_body, tyre_deflection and
 * tyre_load z_road; z and z_dot are states. */
#ifdef SEMI_ACTIVE
#define NP 6
#define NU 4
#define NY 7
enum { K_SPRING, C_MIN, C_MAX, K_TYRE, MASS, STATIC_LOAD };
#else
#define NP 5
#define NU 3
#define NY 6
enum { K_SPRING, DAMPING, K_TYRE, MASS, STATIC_LOAD };
#endif
#define NX 2  /* z, z' */
#define STATE_NAMES {"z", "z_dot"}
#include <stddef.h>
static int check(const double *p, char *why, size_t n);
static void rhs(const double *p, const double *u, const double *x, double *dx);
static void outputs(const double *p, const double *u, const double *x, double *y);
#include "component.h"

enum { Z_BODY, V_BODY, Z_ROAD, C_COMMAND };

static int check(const double *p, char *why, size_t n) {
    if (!(p[MASS] > 0.0)) { snprintf(why, n, "m_unsprung = %g must be > 0", p[MASS]); return 1; }
    if (!(p[K_SPRING] >= 0.0)) { snprintf(why, n, "k_spring = %g must be >= 0", p[K_SPRING]); return 1; }
    if (!(p[K_TYRE] > 0.0)) { snprintf(why, n, "k_tyre = %g must be > 0", p[K_TYRE]); return 1; }
#ifdef SEMI_ACTIVE
    if (!(p[C_MIN] >= 0.0)) { snprintf(why, n, "c_min = %g must be >= 0", p[C_MIN]); return 1; }
    if (!(p[C_MAX] >= p[C_MIN])) { snprintf(why, n, "c_max = %g must be >= c_min = %g", p[C_MAX], p[C_MIN]); return 1; }
#else
    if (!(p[DAMPING] >= 0.0)) { snprintf(why, n, "damping = %g must be >= 0", p[DAMPING]); return 1; }
#endif
    return 0;
}
/* the damping coefficient the damper delivers */
static double damping(const double *p, const double *u) {
#ifdef SEMI_ACTIVE
    return fmin(fmax(u[C_COMMAND], p[C_MIN]), p[C_MAX]);
#else
    return p[DAMPING];
#endif
}
static double force(const double *p, const double *u, const double *x) {
    return p[K_SPRING] * (x[0] - u[Z_BODY]) + damping(p, u) * (x[1] - u[V_BODY]);
}
static void rhs(const double *p, const double *u, const double *x, double *dx) {
    dx[0] = x[1];
    dx[1] = (-p[K_TYRE] * (x[0] - u[Z_ROAD]) - force(p, u, x)) / p[MASS];
}
static void outputs(const double *p, const double *u, const double *x, double *y) {
    y[0] = force(p, u, x);
    y[1] = x[0] - u[Z_BODY];
    y[2] = x[0] - u[Z_ROAD];
    y[3] = p[STATIC_LOAD] + p[K_TYRE] * (u[Z_ROAD] - x[0]);
    y[4] = x[0];
    y[5] = x[1];
#ifdef SEMI_ACTIVE
    y[6] = damping(p, u);
#endif
}
