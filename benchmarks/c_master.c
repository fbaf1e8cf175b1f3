/* A co-simulation master written in C over benchmarks/halfcar_native.c's FMU: per design it
 * does the FMI calls cosim-opt's evaluator does (reset, setup, parameters, initialisation,
 * then per step heights, input derivatives of orders 1 and 2, do step, outputs) and the
 * objectives. Usage: c_master LIBRARY DESIGNS ROUNDS; prints the median ms per design. */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"

#define N 450
static double bump(double t) {
    return ((t >= 0.5 && t <= 0.75) || (t >= 3.0 && t <= 3.25)) ? 0.04 * (1 - cos(8 * M_PI * t)) : 0.0;
}
static double now(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts); return ts.tv_sec + 1e-9 * ts.tv_nsec; }
static int cmp(const void *a, const void *b) { double d = *(double *)a - *(double *)b; return (d > 0) - (d < 0); }
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {}

int main(int argc, char **argv) {
    void *lib = dlopen(argv[1], RTLD_NOW);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 1; }
    int designs = atoi(argv[2]), rounds = atoi(argv[3]);
#define F(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name)
    F(Instantiate); F(Reset); F(SetupExperiment); F(EnterInitializationMode); F(ExitInitializationMode);
    F(SetReal); F(GetReal); F(SetRealInputDerivatives); F(DoStep);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("car", fmi2CoSimulation, "{halfcar-native}", "", &cb, 0, 0);
    static double z[N + 1][2], dz[N + 1][2], ddz[N + 1][2];
    const double h = 0.01, delay = 2.7 / 30.0;
    for (int k = 0; k <= N; k++)
        for (int w = 0; w < 2; w++) {
            double t = k * h - w * delay, z0 = bump(t), zm = bump(t + h / 2), z1 = k < N ? bump(t + h) : z0;
            z[k][w] = z0;
            dz[k][w] = k < N ? (-3 * z0 + 4 * zm - z1) / h : 0;
            ddz[k][w] = k < N ? 4 * (z0 - 2 * zm + z1) / (h * h) : 0;
        }
    const fmi2ValueReference par[6] = {6, 7, 8, 9, 10, 11}, in[2] = {12, 13}, out[4] = {14, 15, 16, 17};
    const fmi2ValueReference der[4] = {12, 13, 12, 13};
    const fmi2Integer order[4] = {1, 1, 2, 2};
    double *times = malloc(rounds * sizeof(double)), check = 0;
    for (int r = 0; r < rounds; r++) {
        double t0 = now();
        for (int d = 0; d < designs; d++) {
            double p[6] = {5000 + 100 * d, 6000 + 50 * d, 600 + 10 * d, 700, 80000, 120000 - 100 * d};
            double y[4], J[4] = {0, 0, 0, 0};
            Reset(c); SetupExperiment(c, 0, 0, 0, 1, 4.5);
            SetReal(c, par, 6, p);
            EnterInitializationMode(c); SetReal(c, in, 2, z[0]); ExitInitializationMode(c);
            GetReal(c, out, 4, y);
            for (int i = 0; i < 4; i++) J[i] += y[i] * y[i];
            for (int k = 0; k < N; k++) {
                double dv[4] = {dz[k][0], dz[k][1], ddz[k][0], ddz[k][1]};
                SetReal(c, in, 2, z[k]);
                SetRealInputDerivatives(c, der, 4, order, dv);
                DoStep(c, k * h, h, 1);
                GetReal(c, out, 4, y);
                for (int i = 0; i < 4; i++) J[i] += y[i] * y[i];
            }
            check += sqrt(J[0]);
        }
        times[r] = (now() - t0) / designs;
    }
    qsort(times, rounds, sizeof(double), cmp);
    printf("%.6f %.6f %.6f %.6f\n", 1e3 * times[rounds / 2], 1e3 * times[0], 1e3 * times[rounds - 1], check);
    return 0;
}
