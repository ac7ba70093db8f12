/* PTR as scvx/solver.py runs it with the model of scvx/models/ptr.py: one iteration is the subproblem's
   values at the reference (scvx/subproblem.py: reference_values; scvx/step.py: quadratic_values), one
   conic solve, the candidate rated (scvx/step.py: evaluate_candidate), PTR's convergence test, the step
   taken whenever its merit is finite, and the exact-penalty safeguard (scvx/step.py: penalty_safeguard).
   PTR has no radius update and no second-order correction; its region is a wide safety box. Each
   function below names the Python it mirrors; the statements keep its order of operations. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <string.h>
#include <time.h>

#include "derivatives.h"
#include "ptr.h"
#include "qoco_custom.h"

static Workspace work;  /* the generated solver's one static workspace */

/* the iteration state and its scratch, all static */
static double z[PTR_NZ], g[PTR_NDYN], jnz[PTR_JAC_NNZ], lam[PTR_NDYN];
static double zc[PTR_NZ], gc[PTR_NDYN], lin[PTR_NDYN], cvec[PTR_NDYN];
static double dstep[PTR_NFREE], lo[PTR_NFREE], hi[PTR_NFREE], qf[PTR_NFREE], dirs[PTR_NSITES_1][PTR_NU];
static double Aeq[PTR_AEQ_NNZ_1], G[PTR_G_NNZ], q[PTR_QN], beq[PTR_QP_1], h[PTR_QM];
static double fixed_value[PTR_NFIXED];

/* CasADi's calling convention, with its work arrays sized once (the larger of the two functions) */
static const casadi_real* cas_arg[PTR_CAS_SZ_ARG];
static casadi_real* cas_res[PTR_CAS_SZ_RES];
static casadi_int cas_iw[PTR_CAS_SZ_IW];
static casadi_real cas_w[PTR_CAS_SZ_W];

static double deriv_s, conic_s;

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

const char* ptr_status_name(int status) {
    static const char* names[] = {"converged", "max_iterations", "subproblem_failed", "trust_region_collapsed",
                                  "nonfinite_linearization"};
    return status >= 0 && status <= PTR_NONFINITE_LINEARIZATION ? names[status] : "unknown";
}

/* DynamicsLinearization.residual: g_dyn(z) */
static void residual(const double* zz, double* out) {
    double t0 = now();
    cas_arg[0] = zz;
    cas_res[0] = out;
    g_dyn(cas_arg, cas_res, cas_iw, cas_w, 0);
    deriv_s += now() - t0;
}

/* DynamicsLinearization.jacobian_blocks: the Jacobian's nonzeros in CasADi's order */
static void jacobian(const double* zz) {
    double t0 = now();
    cas_arg[0] = zz;
    cas_res[0] = jnz;
    jac_g_dyn(cas_arg, cas_res, cas_iw, cas_w, 0);
    deriv_s += now() - t0;
}

/* max |v_i|, NaN when any entry is not finite (scvx/state.py: inf_norm) */
static double inf_norm(const double* v, int n) {
    double m = 0.0;
    for (int i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return NAN;
        if (fabs(v[i]) > m) m = fabs(v[i]);
    }
    return m;
}

/* max |v_i| as numpy's np.max(np.abs(v)): NaN when any entry is NaN (an infinite entry is the max) */
static double max_abs(const double* v, int n) {
    double m = 0.0;
    for (int i = 0; i < n; ++i) {
        double a = fabs(v[i]);
        if (isnan(a)) return NAN;
        if (a > m) m = a;
    }
    return m;
}

/* Layout.objective: the linear objective's gradient times z */
static double objective(const double* zz) {
    double f = 0.0;
    for (int i = 0; i < PTR_NZ; ++i) f += ptr_grad[i] * zz[i];
    return f;
}

/* scvx/state.py: merit, J = f + sum lam_i |g_i| (PTR has no sigma term) */
static double merit(const double* zz, const double* gg) {
    double s = 0.0;
    for (int i = 0; i < PTR_NDYN; ++i) s += lam[i] * fabs(gg[i]);
    return objective(zz) + s;
}

/* Layout.project: into the variable bounds (NaN stays NaN), fixed entries set exactly */
static void project(double* zz) {
    for (int i = 0; i < PTR_NZ; ++i) {
        double v = zz[i];
        if (v < ptr_lbz[i]) v = ptr_lbz[i];
        if (v > ptr_ubz[i]) v = ptr_ubz[i];
        zz[i] = v;
    }
    for (int i = 0; i < PTR_NFIXED; ++i) zz[ptr_fixed[i]] = fixed_value[i];
}

/* scvx/state.py: lift_thrust, controls below T_min scaled up to it (the body x-axis when zero) */
static void lift_thrust(double* zz) {
    for (int k = 0; k < PTR_K; ++k) {
        double* u = zz + PTR_IX_U + PTR_NU * k;
        double nrm = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
        if (!(nrm < PTR_T_MIN)) continue;
        if (nrm > 0) {
            double f = PTR_T_MIN / nrm;
            u[0] *= f; u[1] *= f; u[2] *= f;
        } else {
            u[0] = PTR_T_MIN; u[1] = 0.0; u[2] = 0.0;
        }
    }
}

/* J z over row r's free columns, in row-major block order (the dense block product J_k z[cols_k]) */
static void jac_times(const double* zz, double* out) {
    for (int r = 0; r < PTR_NDYN; ++r) out[r] = 0.0;
    for (int i = 0; i < PTR_NJAC; ++i) out[ptr_jac_row[i]] += jnz[ptr_jac_src[i]] * zz[ptr_jac_col[i]];
}

void ptr_init(void) {
    set_default_settings(&work);
    load_data(&work);
    PTR_QOCO_SETTINGS(&work);
}

void ptr_guess(const double* x0, double tf, double* zz) {
    const int N = PTR_N_NODES;
    const double m_end = PTR_M_WET - 0.5 * (PTR_M_WET - PTR_M_DRY);
    const double step = 1.0 / (double)(N - 1);
    memset(zz, 0, sizeof(double) * PTR_NZ);
    for (int k = 0; k < N; ++k) {
        double t = k == N - 1 ? 1.0 : (double)k * step;  /* numpy.linspace(0, 1, N) */
        double* x = zz + PTR_NX * k;
        x[0] = (1 - t) * x0[0] + t * m_end;
        for (int i = 0; i < 3; ++i) {
            x[1 + i] = (1 - t) * x0[1 + i] + t * ptr_r_final[i];
            x[4 + i] = (1 - t) * x0[4 + i] + t * ptr_v_final[i];
        }
        x[10] = 1.0;  /* upright attitude, q = (0, 0, 0, 1); omega = 0 */
    }
    for (int k = 0; k < PTR_K; ++k) {
        double T = 1.0 * zz[PTR_NX * k] * PTR_G_NORM;
        if (T < PTR_T_MIN) T = PTR_T_MIN;
        if (T > PTR_T_MAX) T = PTR_T_MAX;
        zz[PTR_IX_U + PTR_NU * k] = T;
        zz[PTR_IX_U + PTR_NU * k + 2] = PTR_TZ_GUESS;
    }
    zz[PTR_IX_S] = tf;
    /* Transcription.stage_guess: each lifted stage at (1 - c_i) x_k + c_i x_{k+1} */
    double* y = zz + PTR_IX_Y;
    for (int k = 0; k < PTR_K; ++k) {
        const double *xk = zz + PTR_NX * k, *x1 = zz + PTR_NX * (k + 1);
        for (int s = 0; s < PTR_N_STAGES; ++s) {
            double c = ptr_stage_c[s];
            for (int i = 0; i < PTR_NX; ++i) *y++ = (1 - c) * xk[i] + c * x1[i];
        }
    }
}

/* reference_values + quadratic_values: the subproblem's parameters at the reference, then QOCO's arrays
   by the index maps (compare/export/plan.py: assemble). 0 when a value is not finite. */
static int subproblem_values(double eta) {
    int finite = 1;
    for (int i = 0; i < PTR_NJAC; ++i) finite &= isfinite(jnz[ptr_jac_src[i]]) != 0;
    for (int s = 0; s < PTR_NSITES; ++s) {
        const double* u = z + PTR_IX_U + PTR_NU * ptr_control_sites[s];
        double nrm = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
        for (int i = 0; i < PTR_NU; ++i) dirs[s][i] = nrm > 0 ? u[i] / nrm : (i == 0 ? 1.0 : 0.0);
        for (int i = 0; i < PTR_NU; ++i) finite &= isfinite(dirs[s][i]) != 0;
    }
    jac_times(z, cvec);  /* c_k = g_k(z) - J_k z[cols_k] */
    for (int r = 0; r < PTR_NDYN; ++r) {
        cvec[r] = g[r] - cvec[r];
        finite &= isfinite(cvec[r]) && isfinite(lam[r]);
    }
    for (int j = 0; j < PTR_NFREE; ++j) {
        double zf = z[ptr_free[j]], rad = eta * ptr_scale_free[j];
        lo[j] = fmax(ptr_lbf[j], zf - rad);  /* np.maximum / np.minimum: NaN propagates */
        hi[j] = fmin(ptr_ubf[j], zf + rad);
        if (isnan(zf - rad)) lo[j] = NAN;
        if (isnan(zf + rad)) hi[j] = NAN;
        qf[j] = ptr_grad[ptr_free[j]] - ptr_H_diag[j] * zf + 0.0;  /* grad - P zbar (+ PTR's zero extra q) */
        finite &= isfinite(lo[j]) && isfinite(hi[j]) && isfinite(zf) && isfinite(qf[j]);
    }
    finite &= isfinite(eta) != 0;
    if (!finite) return 0;
    memcpy(Aeq, ptr_Aeq_base, sizeof(Aeq));
    memcpy(G, ptr_G_base, sizeof(G));
    memcpy(beq, ptr_beq_base, sizeof(beq));
    memcpy(h, ptr_h_base, sizeof(h));
    memcpy(q, ptr_q_base, sizeof(q));
    for (int i = 0; i < PTR_NJAC; ++i) Aeq[ptr_jac_eq[i]] = jnz[ptr_jac_src[i]];
    for (int r = 0; r < PTR_NDYN; ++r) {
        beq[ptr_c_eq[r]] = -cvec[r];
        q[ptr_lam_q1[r]] = lam[r];
        q[ptr_lam_q2[r]] = lam[r];
    }
    for (int j = 0; j < PTR_NFREE; ++j) {
        h[ptr_lo_h[j]] = -lo[j];
        h[ptr_hi_h[j]] = hi[j];
        q[ptr_qf_q[j]] = qf[j];
    }
    for (int i = 0; i < PTR_NTA; ++i) {
        const double* e = dirs[ptr_t_site_index[i]];
        const double* d = ptr_t_DA + PTR_NU * i;
        G[ptr_t_g[i]] = ptr_t_A0[i] + (d[0] * e[0] + d[1] * e[1] + d[2] * e[2]);
    }
    for (int i = 0; i < PTR_NTB; ++i) {
        const double* e = dirs[ptr_t_hsite_index[i]];
        const double* d = ptr_t_Db + PTR_NU * i;
        h[ptr_t_h[i]] = ptr_t_b0[i] + (d[0] * e[0] + d[1] * e[1] + d[2] * e[2]);
    }
    return 1;
}

/* scvx/backends/qoco_custom.py: solve, as its C shim does it (settings and all data written, then the
   generated solve); 1 when the answer is usable (solved, or solved inaccurately, and finite). */
static int conic_solve(int* iters) {
    double t0 = now();
    PTR_QOCO_SETTINGS(&work);
    update_P(&work, (double*)ptr_P_const);
    if (PTR_QP > 0) update_A(&work, Aeq);
    update_G(&work, G);
    update_c(&work, q);
    if (PTR_QP > 0) update_b(&work, beq);
    update_h(&work, h);
    work.sol.iters = 0;
    work.sol.status = QOCO_CUSTOM_UNSOLVED;
    qoco_custom_solve(&work);
    conic_s += now() - t0;
    *iters = work.sol.iters;
    int ok = work.sol.status == QOCO_CUSTOM_SOLVED || work.sol.status == QOCO_CUSTOM_SOLVED_INACCURATE;
    for (int i = 0; ok && i < PTR_QN; ++i) ok = isfinite(work.sol.x[i]);
    for (int i = 0; ok && i < PTR_QM; ++i) ok = isfinite(work.sol.z[i]);
    return ok;
}

void ptr_solve(const double* x0, const double* z_guess, PtrResult* r) {
    double t_start = now();
    deriv_s = conic_s = 0.0;
    memset(r, 0, sizeof(*r));
    ptr_init();  /* as every Python solve sets its back-end up anew (ClarabelSubproblem.fresh) */
    for (int i = 0; i < PTR_NFIXED; ++i) fixed_value[i] = ptr_fixed_value[i];
    for (int i = 0; i < PTR_NX; ++i) fixed_value[i] = x0[i];  /* z's first fixed block is x_0 */
    /* start_state: the guess projected, thrust lifted, linearized; PTR's region starts at ptr_radius */
    memcpy(z, z_guess, sizeof(z));
    project(z);
    lift_thrust(z);
    residual(z, g);
    jacobian(z);
    memcpy(lam, ptr_lam0, sizeof(lam));
    double eta = PTR_RADIUS;
    int status = PTR_MAX_ITERATIONS, failures = 0, increases = 0, worse_streak = 0, it = 0;
    for (int iter = 1; iter <= PTR_MAX_ITER; ++iter) {
        it = iter;
        double radius = eta, defect_inf = inf_norm(g, PTR_NDYN);
        if (!subproblem_values(eta)) {
            status = PTR_NONFINITE_LINEARIZATION;
            break;
        }
        int iters = 0;
        r->solves += 1;
        int ok = conic_solve(&iters);
        r->conic_iterations += iters;
        if (!ok) {  /* after_failure: QOCO proves nothing infeasible, so the region shrinks */
            failures += 1;
            eta *= PTR_SHRINK;
            if (failures >= PTR_MAX_FAILURES) { status = PTR_SUBPROBLEM_FAILED; break; }
            if (eta < PTR_ETA_MIN) { status = PTR_TRUST_REGION_COLLAPSED; break; }
            continue;
        }
        failures = 0;
        /* evaluate_candidate */
        memcpy(zc, z, sizeof(zc));
        for (int j = 0; j < PTR_NFREE; ++j) zc[ptr_free[j]] = work.sol.x[j];
        project(zc);
        jac_times(zc, lin);
        for (int i = 0; i < PTR_NDYN; ++i) lin[i] += cvec[i];
        double vc_inf = max_abs(lin, PTR_NDYN);
        for (int j = 0; j < PTR_NFREE; ++j) dstep[j] = (zc[ptr_free[j]] - z[ptr_free[j]]) / ptr_scale_free[j];
        double step = max_abs(dstep, PTR_NFREE);
        residual(zc, gc);
        double Jc = merit(zc, gc), defect_c = inf_norm(gc, PTR_NDYN);
        /* PTR.converged: a step within ptr_step_tol to a candidate that holds the dynamics */
        if (step <= PTR_STEP_TOL && defect_c <= PTR_FEAS_TOL) {
            memcpy(z, zc, sizeof(z));
            memcpy(g, gc, sizeof(g));
            status = PTR_CONVERGED;
            break;
        }
        /* PTR.accept: every solved step with a finite merit is taken */
        int accept = isfinite(Jc) != 0;
        if (accept) {
            memcpy(z, zc, sizeof(z));
            memcpy(g, gc, sizeof(g));
            jacobian(z);
        }
        /* penalty_safeguard */
        int worse = accept && vc_inf > PTR_VC_TOL && defect_c > defect_inf;
        worse_streak = worse ? worse_streak + 1 : 0;
        double gmax = max_abs(g, PTR_NDYN);
        int stuck = eta < PTR_ETA_MIN && gmax > PTR_FEAS_TOL;
        int chose_nu = vc_inf > PTR_VC_TOL && step < 0.5 * radius;
        if ((chose_nu || stuck || worse_streak >= PTR_WORSE_STREAK) && increases < PTR_LAM_MAX_INCREASES) {
            increases += 1;
            worse_streak = 0;
            for (int i = 0; i < PTR_NDYN; ++i) lam[i] = lam[i] * PTR_LAM_INCREASE;
            if (stuck && eta < PTR_ETA0) eta = PTR_ETA0;
        }
        if (eta < PTR_ETA_MIN) { status = PTR_TRUST_REGION_COLLAPSED; break; }
    }
    memcpy(r->z, z, sizeof(z));
    r->status = status;
    r->iterations = it;
    r->penalty_increases = increases;
    r->objective = objective(z);
    r->defect_inf = inf_norm(g, PTR_NDYN);
    r->derivatives_s = deriv_s;
    r->conic_s = conic_s;
    r->total_s = now() - t_start;
}
