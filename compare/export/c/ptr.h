/* Penalized trajectory refinement (PTR) on one transcription, as `scvx/models/ptr.py` runs it under the
   `ptr` recipe with the qoco-custom conic back-end. Static memory only: every array is sized by
   ptr_data.h, written by `python -m compare export`. */
#ifndef PTR_H
#define PTR_H

#include "ptr_data.h"

/* the endings of scvx/solver.py (only "converged" is a success) */
enum { PTR_CONVERGED, PTR_MAX_ITERATIONS, PTR_SUBPROBLEM_FAILED, PTR_TRUST_REGION_COLLAPSED,
       PTR_NONFINITE_LINEARIZATION };

typedef struct {
    double z[PTR_NZ];          /* the answer: X (N x 14), U (K x 3), s = t_f */
    int status;
    int iterations;
    int solves;                /* conic solves */
    int conic_iterations;      /* interior-point iterations over them */
    int penalty_increases;
    double objective;          /* f(z) */
    double defect_inf;         /* max |g_dyn(z)| */
    double derivatives_s;      /* g_dyn and its Jacobian (the CasADi-generated functions) */
    double conic_s;            /* QOCO's data update and solve */
    double total_s;            /* the whole solve, guess to answer */
} PtrResult;

const char* ptr_status_name(int status);
/* The conic solver's workspace: its defaults, the generated data, then the recipe's settings. Once. */
void ptr_init(void);
/* The straight-line guess of `ocp.problem.straight_line_guess` from the initial state x0 at t_f = tf,
   with the recipe's lateral thrust. */
void ptr_guess(const double* x0, double tf, double* z);
/* PTR from z_guess with the initial state x0 (the first 14 entries of z are fixed to it). */
void ptr_solve(const double* x0, const double* z_guess, PtrResult* r);

#endif
