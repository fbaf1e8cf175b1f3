/* cosim-opt's co-simulation master loop in C: the set-inputs / input-derivatives / do-step /
 * get-outputs sequence of one whole simulation, calling the FMU's own functions (whose
 * addresses fmpy's loaded library gives) with no Python between the steps. Compiled once per
 * machine with the system's C compiler (fmi/compiled.py, whose SIGNATURES table is the one
 * Python description of these two functions: change both together); the Python loop in
 * fmi/python_loop.py is the reference it is tested against and the fallback without a compiler.
 *
 * Returns 0, or the first status > 1 (warning) with *where the step index and *which the
 * call that failed: 0 set inputs, 1 input derivatives, 2 do step, 3 get outputs; or, where an
 * FMI 3 FMU asks to stop (terminateSimulation), TERMINATED with *stopped_at its last
 * successful time. An FMI 2 fmi2Discard is returned as a failure: Python asks the FMU
 * (fmi2Terminated) whether it meant a stop, the same way for both loops (plan.step_failure). */
#include <stdbool.h>
#include <stddef.h>

typedef int (*set_real_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_t)(void *, const unsigned int *, size_t, double *);
typedef int (*set_derivatives_t)(void *, const unsigned int *, size_t, const int *, const double *);
typedef int (*do_step2_t)(void *, double, double, int);
typedef int (*set_float64_t)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*get_float64_t)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*do_step3_t)(void *, double, double, bool, bool *, bool *, bool *, double *);

#define TERMINATED 100  /* plan.TERMINATED */
#define FAIL(k, call) do { *where = (k); *which = (call); return s; } while (0)

int run_fmi2(void *c, set_real_t set_real, set_derivatives_t set_derivatives, do_step2_t do_step,
             get_real_t get_real, const unsigned int *in_vr, size_t n_in, const double *U,
             const unsigned char *changed, const unsigned int *der_vr, size_t n_der, const int *orders,
             const double *D, const unsigned int *out_vr, size_t n_out, double *Y, int every, int n_steps,
             const double *t, double h, int *where, int *which)
{
    int s = get_real(c, out_vr, n_out, Y);
    if (s > 1) FAIL(0, 3);
    for (int k = 0; k < n_steps; k++) {
        if (n_in && changed[k]) {
            s = set_real(c, in_vr, n_in, U + (size_t)k * n_in);
            if (s > 1) FAIL(k, 0);
        }
        if (n_der) {
            s = set_derivatives(c, der_vr, n_der, orders, D + (size_t)k * n_der);
            if (s > 1) FAIL(k, 1);
        }
        s = do_step(c, t[k], h, 1);
        if (s > 1) FAIL(k, 2);
        if ((k + 1) % every == 0) {
            s = get_real(c, out_vr, n_out, Y + (size_t)((k + 1) / every) * n_out);
            if (s > 1) FAIL(k + 1, 3);
        }
    }
    return 0;
}

int run_fmi3(void *c, set_float64_t set_float64, do_step3_t do_step, get_float64_t get_float64,
             const unsigned int *in_vr, size_t n_in, const double *U, const unsigned char *changed,
             const unsigned int *out_vr, size_t n_out, double *Y, int every, int n_steps, const double *t,
             double h, int *where, int *which, double *stopped_at)
{
    bool event, terminate, early;
    double last;
    int s = get_float64(c, out_vr, n_out, Y, n_out);
    if (s > 1) FAIL(0, 3);
    for (int k = 0; k < n_steps; k++) {
        if (n_in && changed[k]) {
            s = set_float64(c, in_vr, n_in, U + (size_t)k * n_in, n_in);
            if (s > 1) FAIL(k, 0);
        }
        terminate = false;
        s = do_step(c, t[k], h, true, &event, &terminate, &early, &last);
        if (terminate && s <= 2) { *stopped_at = last; s = TERMINATED; FAIL(k, 2); }
        if (s > 1) FAIL(k, 2);
        if ((k + 1) % every == 0) {
            s = get_float64(c, out_vr, n_out, Y + (size_t)((k + 1) / every) * n_out, n_out);
            if (s > 1) FAIL(k + 1, 3);
        }
    }
    return 0;
}
