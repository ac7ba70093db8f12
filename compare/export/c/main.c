/* The exported guidance as a program: PTR from the straight-line guess, repeated, its answer and timing
   printed as one JSON object on stdout.

       ptr_guidance [--tf S] [--x0 m,rx,ry,rz,vx,vy,vz,q1,q2,q3,q4,wx,wy,wz] [--repeats R]

   --tf: the guess's final time (default: the recipe's guess.s); --x0: the initial state (default: the
   problem's, from configs/rocket.toml); --repeats: solves timed (default 10; every one from the guess). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ptr.h"

static PtrResult result;
static double z_guess[PTR_NZ];
static double times[4][PTR_MAX_REPEATS];  /* total, derivatives, conic, rest, per repeat */

static int by_value(const void* a, const void* b) {
    double x = *(const double*)a, y = *(const double*)b;
    return (x > y) - (x < y);
}

static void spread(const char* name, double* v, int n, int last) {
    double s[PTR_MAX_REPEATS];
    memcpy(s, v, sizeof(double) * (size_t)n);
    qsort(s, (size_t)n, sizeof(double), by_value);
    double median = n % 2 ? s[n / 2] : 0.5 * (s[n / 2 - 1] + s[n / 2]);
    printf("\"%s\": {\"min\": %.9g, \"median\": %.9g, \"all\": [", name, s[0], median);
    for (int i = 0; i < n; ++i) printf("%s%.9g", i ? ", " : "", v[i]);
    printf("]}%s", last ? "" : ", ");
}

static int fail(const char* what) {
    fprintf(stderr, "error: %s\n", what);
    return 2;
}

int main(int argc, char** argv) {
    double x0[PTR_NX], tf = PTR_S_GUESS;
    int repeats = 10;
    memcpy(x0, ptr_x_init, sizeof(x0));
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--tf") && i + 1 < argc) {
            char* end;
            tf = strtod(argv[++i], &end);
            if (*end || !(tf > 0)) return fail("--tf must be a positive number");
        } else if (!strcmp(argv[i], "--repeats") && i + 1 < argc) {
            repeats = atoi(argv[++i]);
            if (repeats < 1 || repeats > PTR_MAX_REPEATS) return fail("--repeats must be in [1, 1000]");
        } else if (!strcmp(argv[i], "--x0") && i + 1 < argc) {
            char* p = argv[++i];
            for (int j = 0; j < PTR_NX; ++j) {
                char* end;
                x0[j] = strtod(p, &end);
                if (end == p || (j < PTR_NX - 1 && *end != ',') || (j == PTR_NX - 1 && *end)) {
                    return fail("--x0 takes 14 comma-separated numbers: m, r (3), v (3), q (4, scalar last), omega (3)");
                }
                p = end + 1;
            }
        } else {
            return fail("usage: ptr_guidance [--tf S] [--x0 m,rx,...,wz] [--repeats R]");
        }
    }
    ptr_guess(x0, tf, z_guess);
    for (int k = 0; k < repeats; ++k) {
        ptr_solve(x0, z_guess, &result);
        times[0][k] = result.total_s;
        times[1][k] = result.derivatives_s;
        times[2][k] = result.conic_s;
        times[3][k] = result.total_s - result.derivatives_s - result.conic_s;
    }
    const double* zz = result.z;
    printf("{\"method\": \"%s\", \"objective\": \"%s\", \"variant\": \"ptr\", \"conic_solver\": \"qoco-custom\", ",
           PTR_METHOD, PTR_OBJECTIVE);
    printf("\"status\": \"%s\", \"iterations\": %d, \"solves\": %d, \"conic_iterations\": %d, ",
           ptr_status_name(result.status), result.iterations, result.solves, result.conic_iterations);
    printf("\"penalty_increases\": %d, \"objective_value\": %.17g, \"max_dyn_violation\": %.17g, ",
           result.penalty_increases, result.objective, result.defect_inf);
    printf("\"m_final\": %.17g, \"t_final\": %.17g, \"tf_guess\": %.17g, \"x0\": [", zz[PTR_NX * (PTR_N_NODES - 1)],
           zz[PTR_IX_S], tf);
    for (int i = 0; i < PTR_NX; ++i) printf("%s%.17g", i ? ", " : "", x0[i]);
    printf("], \"nodes\": [");
    for (int k = 0; k < PTR_N_NODES; ++k) {
        printf("%s[", k ? ", " : "");
        for (int i = 0; i < PTR_NX; ++i) printf("%s%.17g", i ? ", " : "", zz[PTR_NX * k + i]);
        printf("]");
    }
    printf("], \"controls\": [");
    for (int k = 0; k < PTR_K; ++k) {
        const double* u = zz + PTR_IX_U + PTR_NU * k;
        printf("%s[%.17g, %.17g, %.17g]", k ? ", " : "", u[0], u[1], u[2]);
    }
    printf("], \"repeats\": %d, \"times\": {", repeats);
    spread("total_s", times[0], repeats, 0);
    spread("derivatives_s", times[1], repeats, 0);
    spread("conic_s", times[2], repeats, 0);
    spread("rest_s", times[3], repeats, 1);
    printf("}}\n");
    return 0;
}
