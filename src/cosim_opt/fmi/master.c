/* cosim-opt's co-simulation master loop in C: the set-inputs / input-derivatives / do-step /
 * get-outputs sequence of one whole simulation of a system of components (a single FMU is a
 * system of one), calling the FMUs' own functions (whose addresses fmpy's loaded libraries
 * give) with no Python between the steps. Compiled once per machine with the system's C
 * compiler (fmi/compiled.py, whose SIGNATURES table is the one Python description of run_system:
 * change both together); the Python loop in fmi/python_loop.py is the reference it is tested
 * against and the fallback without a compiler; fmi/plan.py describes the plan.
 *
 * Per step, each component in turn gets its inputs: one fed by the study alone in one unit
 * (row_start[j] >= 0) its row of R as it is, values then the derivatives it is sent (the
 * single FMU's case: no work per step but the calls); any other from the signal table S (external values
 * and derivatives, or a connection's past or fresh values, interpolated or extrapolated as
 * input_values does; a connection between two units as in_gain * value + in_offset, its
 * derivatives times in_gain) where changed[k] says, the derivatives of the inputs in_der
 * marks, steps, and writes its outputs into S's next row (every every-th step). Returns 0, or
 * the first status > 1 (warning) with *who the component's index in the plan, *where the step
 * index and *which the call that failed: 0 set inputs, 1 input derivatives, 2 do step, 3 get
 * outputs; or, where an FMI 3 FMU asks to stop (terminateSimulation), TERMINATED with
 * *stopped_at its last successful time. An FMI 2 fmi2Discard is returned as a failure: Python
 * asks the FMU (fmi2Terminated) whether it meant a stop, the same way for both loops
 * (plan.step_failure).
 *
 * Also the FMUs' logger (fmi/c_log.py): an FMU that logs every call, whatever categories it is
 * told, costs a count here and no Python; its warnings and errors are kept, formatted, for a
 * failed design's reason. */
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef int (*set_real_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_t)(void *, const unsigned int *, size_t, double *);
typedef int (*set_derivatives_t)(void *, const unsigned int *, size_t, const int *, const double *);
typedef int (*do_step2_t)(void *, double, double, int);
typedef int (*set_float64_t)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*get_float64_t)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*do_step3_t)(void *, double, double, bool, bool *, bool *, bool *, double *);

#define TERMINATED 100  /* plan.TERMINATED */
#define EXTERNAL 0
#define FRESH 2

static void input_values(int k, int n, const int *sig, const int *kind, int interp, const double *S,
                         const double *D1, const double *D2, int n_ext, int n_sig, double h, double *v, double *d1,
                         double *d2)
{
    for (int i = 0; i < n; i++) {
        int s = sig[i];
        double y0 = S[(size_t)k * n_sig + s], a = 0.0, b = 0.0, value = y0;
        if (kind[i] == EXTERNAL) {
            a = D1[(size_t)k * n_ext + s]; b = D2[(size_t)k * n_ext + s];  /* the external signals come first */
        } else if (kind[i] == FRESH) {
            double yn = S[(size_t)(k + 1) * n_sig + s];
            if (interp == 0) value = yn;
            else if (interp == 2 && k >= 1) {
                double yp = S[(size_t)(k - 1) * n_sig + s];
                a = (yn - yp) / (2.0 * h); b = (yn - 2.0 * y0 + yp) / (h * h);
            } else a = (yn - y0) / h;
        } else if (interp == 2 && k >= 2) {
            double y1 = S[(size_t)(k - 1) * n_sig + s], y2 = S[(size_t)(k - 2) * n_sig + s];
            a = (3.0 * y0 - 4.0 * y1 + y2) / (2.0 * h); b = (y0 - 2.0 * y1 + y2) / (h * h);
        } else if (interp >= 1 && k >= 1) {
            a = (y0 - S[(size_t)(k - 1) * n_sig + s]) / h;
        }
        v[i] = value; d1[i] = a; d2[i] = b;
    }
}

int run_system(const uintptr_t *component, const int *version, size_t n_comp, const uintptr_t *set_real,
               const uintptr_t *set_derivatives, const uintptr_t *do_step, const uintptr_t *get_real,
               const int *interp, const int *in_start, const unsigned int *in_vr, const int *in_sig,
               const int *in_kind, const unsigned char *in_der, const int *der_start, const unsigned int *der_vr,
               const int *der_order, const int *row_start, const double *R, int n_rows,
               const unsigned char *changed, const int *every,
               const int *out_start, const unsigned int *out_vr, const int *out_sig,
               const int *ref_start, const unsigned int *ref_vr, const int *ref_sig, const double *in_gain,
               const double *in_offset, double *S, const double *D1, const double *D2, int n_ext, int n_sig, int n_steps,
               const double *t, double h, int *who, int *where, int *which, double *stopped_at)
{
    int max_in = 1, max_out = 1, s = 0;
    for (size_t j = 0; j < n_comp; j++) {
        if (in_start[j + 1] - in_start[j] > max_in) max_in = in_start[j + 1] - in_start[j];
        if (out_start[j + 1] - out_start[j] > max_out) max_out = out_start[j + 1] - out_start[j];
        if (ref_start[j + 1] - ref_start[j] > max_out) max_out = ref_start[j + 1] - ref_start[j];
    }
    /* v: input values; der: first derivatives, then (from der + max_in) second; sent: the
     * derivatives sent (those in_der marks, first then second); y: outputs */
    double *v = malloc(sizeof(double) * (5 * (size_t)max_in + (size_t)max_out)), *der = v + max_in;
    double *sent = v + 3 * (size_t)max_in, *y = v + 5 * (size_t)max_in;
    if (!v) { *which = 2; return 4; }
#define SYSFAIL(j, k, call) do { *who = (int)(j); *where = (k); *which = (call); goto done; } while (0)
    for (int k = 0; k <= n_steps; k++) {  /* k = n_steps: the inputs at the end and the feed-through only */
        bool last = k == n_steps;
        for (size_t j = 0; j < n_comp; j++) {
            void *c = (void *)component[j];
            int a = in_start[j], n = in_start[j + 1] - a, o = out_start[j], m = out_start[j + 1] - o;
            int r = ref_start[j], nr = ref_start[j + 1] - r;
            int ds = der_start[j], nd = der_start[j + 1] - ds;
            bool fmi3 = version[j] == 3;
            const double *row = row_start[j] >= 0 ? R + (size_t)k * n_rows + row_start[j] : NULL;
            if (n && (last ? nr > 0 : changed[j * (size_t)(n_steps + 1) + k])) {
                const double *u = row ? row : v;  /* a row of R: the values, then the derivatives sent */
                if (!row) {
                    if (last) for (int i = 0; i < n; i++) v[i] = S[(size_t)k * n_sig + in_sig[a + i]];
                    else input_values(k, n, in_sig + a, in_kind + a, interp[j], S, D1, D2, n_ext, n_sig, h, v, der,
                                      der + max_in);
                    for (int i = 0; i < n; i++) {  /* units converted; an input of one unit keeps its value bit for bit */
                        double g = in_gain[a + i], o = in_offset[a + i];
                        if (g != 1.0 || o != 0.0) { v[i] = g * v[i] + o; der[i] *= g; der[max_in + i] *= g; }
                    }
                }
                s = fmi3 ? ((set_float64_t)set_real[j])(c, in_vr + a, (size_t)n, u, (size_t)n)
                         : ((set_real_t)set_real[j])(c, in_vr + a, (size_t)n, u);
                if (s > 1) SYSFAIL(j, k, 0);
                if (nr) {  /* feed-through outputs again, now of the inputs' values at t_k */
                    s = fmi3 ? ((get_float64_t)get_real[j])(c, ref_vr + r, (size_t)nr, y, (size_t)nr)
                             : ((get_real_t)get_real[j])(c, ref_vr + r, (size_t)nr, y);
                    if (s > 1) SYSFAIL(j, k, 3);
                    for (int i = 0; i < nr; i++) S[(size_t)k * n_sig + ref_sig[r + i]] = y[i];
                }
                if (last) continue;
                if (nd && !fmi3) {
                    const double *d = row ? row + n : sent;
                    if (!row) {
                        int sd = 0;
                        for (int i = 0; i < n; i++) if (in_der[a + i]) sent[sd++] = der[i];
                        if (interp[j] == 2) for (int i = 0; i < n; i++) if (in_der[a + i]) sent[sd++] = der[max_in + i];
                    }
                    s = ((set_derivatives_t)set_derivatives[j])(c, der_vr + ds, (size_t)nd, der_order + ds, d);
                    if (s > 1) SYSFAIL(j, k, 1);
                }
            }
            if (last) continue;
            if (fmi3) {
                bool event, terminate = false, early;
                double last;
                s = ((do_step3_t)do_step[j])(c, t[k], h, true, &event, &terminate, &early, &last);
                if (terminate && s <= 2) { *stopped_at = last; s = TERMINATED; SYSFAIL(j, k, 2); }
            } else {
                s = ((do_step2_t)do_step[j])(c, t[k], h, 1);
            }
            if (s > 1) SYSFAIL(j, k, 2);
            if (m && (k + 1) % every[j] == 0) {
                double *row = S + (size_t)(k + 1) * n_sig;
                s = fmi3 ? ((get_float64_t)get_real[j])(c, out_vr + o, (size_t)m, y, (size_t)m)
                         : ((get_real_t)get_real[j])(c, out_vr + o, (size_t)m, y);
                if (s > 1) SYSFAIL(j, k + 1, 3);
                for (int i = 0; i < m; i++) row[out_sig[o + i]] = y[i];
            }
        }
    }
    s = 0;
done:
    free(v);
    return s;
}

/* One FMU instance's log, the componentEnvironment (FMI 2) or instanceEnvironment (FMI 3) it
 * is instantiated with: every message counted by status; those above OK (an FMU's OK messages
 * are noise with logging off) formatted into a ring of the newest LOG_KEPT, each cut to LOG_WIDTH. */
#define LOG_KEPT 64
#define LOG_WIDTH 512
#define LOG_STATUSES 6  /* OK, warning, discard, error, fatal, pending; count[6]: a status FMI does not define */

typedef struct {
    long long count[LOG_STATUSES + 1];
    long long kept;  /* messages written to the ring, the newest LOG_KEPT of them held */
    int status[LOG_KEPT];
    char text[LOG_KEPT][LOG_WIDTH];
} fmu_log;

void *log_new(void) { return calloc(1, sizeof(fmu_log)); }
void log_free(void *log) { free(log); }
void log_clear(void *log) { fmu_log *l = log; memset(l->count, 0, sizeof l->count); l->kept = 0; }
long long log_count(const void *log, int status)
{
    return status >= 0 && status <= LOG_STATUSES ? ((const fmu_log *)log)->count[status] : 0;
}
long long log_kept(const void *log) { return ((const fmu_log *)log)->kept; }

/* The i-th message held, oldest first (i < min(kept, LOG_KEPT)), into out; returns its status. */
int log_message(const void *log, long long i, char *out, size_t size)
{
    const fmu_log *l = log;
    long long first = l->kept > LOG_KEPT ? l->kept - LOG_KEPT : 0, slot = (first + i) % LOG_KEPT;
    snprintf(out, size, "%s", l->text[slot]);
    return l->status[slot];
}

static char *log_slot(fmu_log *l, int status)
{
    l->count[status >= 0 && status < LOG_STATUSES ? status : LOG_STATUSES]++;
    if (status == 0) return NULL;
    int slot = (int)(l->kept++ % LOG_KEPT);
    l->status[slot] = status;
    return l->text[slot];
}

static void mark_cut(char *text, int length)  /* length: what snprintf returned */
{
    if (length < 0) snprintf(text, LOG_WIDTH, "(a message its format could not print)");
    else if (length >= LOG_WIDTH) memcpy(text + LOG_WIDTH - 4, "...", 4);
}

/* fmi2CallbackLogger: the message is a printf format, its arguments follow */
void fmi2_log(void *env, const char *instance, int status, const char *category, const char *message, ...)
{
    (void)instance; (void)category;
    char *text = env ? log_slot(env, status) : NULL;
    if (!text) return;
    va_list args;
    va_start(args, message);
    mark_cut(text, message ? vsnprintf(text, LOG_WIDTH, message, args) : snprintf(text, LOG_WIDTH, "(null)"));
    va_end(args);
}

/* fmi3LogMessageCallback: the message as it is */
void fmi3_log(void *env, int status, const char *category, const char *message)
{
    (void)category;
    char *text = env ? log_slot(env, status) : NULL;
    if (text) mark_cut(text, snprintf(text, LOG_WIDTH, "%s", message ? message : "(null)"));
}
