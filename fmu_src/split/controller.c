/* A semi-active damper controller for one corner: continuous skyhook + groundhook ("hybrid") control.
 * The force the damper should put on the body (upwards positive):
 *     F = -c_sky v_body + c_ground v_wheel
 * -c_sky v_body is Karnopp's skyhook damper between the body and an inertial reference (D. Karnopp,
 * M. J. Crosby, R. A. Harwood, "Vibration control using semi-active force generators", ASME J. Eng.
 * for Industry 96(2), 1974); c_ground v_wheel is the reaction on the body of Valasek's groundhook damper
 * between the wheel and the ground, -c_ground v_wheel on the wheel (M. Valasek, M. Novak, Z. Sika,
 * O. Vaculin, "Extended ground-hook - new concept of semi-active control of truck's suspension",
 * Vehicle System Dynamics 27(5-6), 1997). A damper only dissipates: its force on the body is
 * c (v_wheel - v_body) with c in [c_min, c_max]. So the command is c = F / (v_wheel - v_body) where
 * F has the sign of the relative velocity, clipped to [c_min, c_max], and c_min where it has not
 * (the damper cannot push that way: softest is nearest). Near zero relative velocity |F| exceeds
 * c_max |v_rel| and the command saturates at c_max before the division could blow up.
 * With c_sky = c_ground = 0 the command is c_min (F = 0), so c_min = c_max = c gives a passive damper.
 * Value references: 0 c_sky, 1 c_ground, 2 c_min, 3 c_max | inputs 4 v_body, 5 v_wheel
 *   | output 6 c_command (feeds both inputs through). No states. */
#define NP 4
#define NU 2
#define NX 0
#define NY 1
#include <stddef.h>
static int check(const double *p, char *why, size_t n);
static void outputs(const double *p, const double *u, const double *x, double *y);
#include "component.h"

static int check(const double *p, char *why, size_t n) {
    static const char *const names[NP] = {"c_sky", "c_ground", "c_min", "c_max"};
    for (int i = 0; i < NP; i++) {
        if (!(p[i] >= 0.0)) { snprintf(why, n, "%s = %g must be >= 0", names[i], p[i]); return 1; }
    }
    if (!(p[3] >= p[2])) { snprintf(why, n, "c_max = %g must be >= c_min = %g", p[3], p[2]); return 1; }
    return 0;
}
static void outputs(const double *p, const double *u, const double *x, double *y) {
    double c_sky = p[0], c_ground = p[1], c_min = p[2], c_max = p[3];
    double F = -c_sky * u[0] + c_ground * u[1], v_rel = u[1] - u[0];
    if (F * v_rel <= 0.0) y[0] = c_min;                 /* not dissipative, or nothing asked */
    else if (fabs(F) >= c_max * fabs(v_rel)) y[0] = c_max;
    else y[0] = fmax(F / v_rel, c_min);
}
