"""The closed loop advanced by compiled code: an error-controlled integrator in C.

`stepper_function` compiles, into one C library, the traced closed loop of
`functions.loop_tape` (the same pure functions, operation by operation), the
reference trajectory in closed form, and an integrator that advances N arms
over an interval [t0, t1]. `systems.fused.SteppedArmLoop` calls it from a
periodic discrete update of a Drake system, so the Python callbacks are one
per update period instead of two per derivative evaluation.

The integrators (`METHODS`), each with its own step-size control per arm:

- "bs3", "dp5": explicit FSAL Runge-Kutta pairs (`TABLEAUX`): Bogacki-Shampine
  3(2) (the scheme of Drake's `runge_kutta3`, three new evaluations per step) or
  Dormand-Prince 5(4) (six), on the error norm

      sqrt(mean_i (err_i / (atol + rtol max(|x_i|, |x_new_i|)))^2) <= 1;

  the log samples by cubic Hermite interpolation of each accepted step (from the
  states and derivatives at its ends; bs3's own continuous extension).
- "bdf": the stiff one, a variable-order (1 to 5), variable-step backward
  differentiation method, the numerical differentiation formulas of Shampine and
  Reichelt (the MATLAB ODE suite's ode15s; quasi-constant steps held as backward
  differences, rescaled when the step changes), solved by Newton's method with the
  closed loop's exact Jacobian (`codegen.jacobian`: the traced loop differentiated
  in forward mode, compiled into the same library), the Jacobian and the Newton
  matrix's LU factors kept until Newton converges too slowly; the error norm
  sqrt(mean_i (err_i / (atol + rtol |x_new_i|))^2) <= 1; at each disturbance edge it
  starts again at order 1 (the history before a jump is not the solution after it),
  its first step chosen from two evaluations (Hairer, Norsett and Wanner, II.4); the
  log samples on the step's interpolating polynomial.

For all of them a step never crosses a disturbance edge (a pulse's or a
sinusoid's ends; a sinusoid is evaluated in closed form inside its piece), and
the torque of a log sample is evaluated at the interpolated state. Each arm is
integrated on its own, with its own steps, so an arm's numbers do not depend on
which arms share its batch (the batched sweeps rely on it). An arm whose state
leaves `bound` (or is not finite) stops; its failure time is kept in its state
and its later samples are NaN.

Layouts, for arms of q joints (the paper's: q = 2; nx = 4q plant states, w = nx + nz,
the loop's state: x and the controller's own state z):

  options  [rtol, atol, h_max, bound, log_period, h_init, t_end] (h_init: the first
           step of the Runge-Kutta pairs; "bdf" chooses its own)
  traj     [q0 (q), qf (q), t0, duration]            (`TrajectorySpec`)
  breaks   (nb,) starts of the disturbance's pieces (breaks[0] = 0);
  ext      (nb, 2q + 4) the disturbance on [breaks[i], breaks[i + 1]):
           [a_1 .. a_q, omega, phi_1 .. phi_q, t_ref, link, motor]: the torque a_j when
           omega = 0, else a_j sin(omega (t - t_ref) + phi_j), applied on the link side
           times `link` and on the motor side times `motor` (1 or 0: the loop's tau_ext
           and tau_motor, `disturbance.side`) (`disturbance_pieces`)
  params   (n, P): the true plants' parameters (`codegen.functions.param_count`)
  state    (n, state_size(w, method)): per arm the time reached and x there (the first
           1 + w entries, for every method), then the method's own (`layout`): the step
           size to try next, the piece, the failure time (< 0: running), the counts of
           accepted steps, rejected steps and derivative evaluations, and what the next
           call needs to go on (a Runge-Kutta pair: xdot, the last step's ends; "bdf":
           the order, the differences, the Jacobian and LU factors, the last step's
           polynomial, and the counts of Jacobians and factorisations)
  log      (n, 5q, m): x[:nx] and tau at the log times k * log_period, k < m,
           each signal's samples contiguous: a call writes those in [t0, t1) in place
           (NaN where an arm has failed), so the whole run's log is one array, and the
           run's logs are views of it

The steps end at the disturbance edges and at t_end only, never at the update
period: a call advances each arm until its last step covers t1, and the next
call first writes the samples of that step beyond t1. So the numbers depend
neither on the period nor on the batch.
"""

from __future__ import annotations

import ctypes

import numpy as np

from fjr_drake.codegen.functions import controller_state_size, loop_tape
from fjr_drake.codegen.jacobian import tangents
from fjr_drake.codegen.tape import Sym, _c, build_library, load_library
from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.laws.reference import REFERENCE_DERIVATIVES, REFERENCE_SIZE, reference_size
from fjr_drake.model.dynamics import n_joints
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.scenario import FUSED_METHODS
from fjr_drake.scenario.signals import P9

__all__ = [
    "EXT_WIDTH",
    "LOG_WIDTH",
    "METHODS",
    "N_JOINTS",
    "N_OPTIONS",
    "PLANT_STATE",
    "Stepper",
    "disturbance_on",
    "disturbance_pieces",
    "ext_width",
    "layout",
    "log_width",
    "reference_source",
    "state_size",
    "stepper_function",
]

#: Joints of the paper's arm (its reference holds q_d and four derivatives per joint);
#: the paper arm's values below are for callers that know they hold that arm; an arm of
#: q joints: `n_joints(nominal)`, `4 * q`, `log_width(q)`, `ext_width(q)`.
N_JOINTS = REFERENCE_SIZE // (REFERENCE_DERIVATIVES + 1)
#: The paper arm's plant state: q, theta, dq, dtheta (q joints: 4q).
PLANT_STATE = 4 * N_JOINTS
N_OPTIONS = 7


def log_width(q: int) -> int:
    """Entries of one log sample of an arm of q joints: x (4q) and tau (q)."""
    return 5 * q


def ext_width(q: int) -> int:
    """Entries of one disturbance piece for q joints: q amplitudes, omega, q phases, t_ref,
    and the link and motor factors."""
    return 2 * q + 4


#: Entries of one log sample of the paper's arm: x[:PLANT_STATE] and tau (q joints:
#: `log_width`).
LOG_WIDTH = log_width(N_JOINTS)
#: Entries of one disturbance piece of the paper's arm (`ext`) (q joints: `ext_width`).
EXT_WIDTH = ext_width(N_JOINTS)
#: The highest order of "bdf".
BDF_MAX_ORDER = 5


def disturbance_pieces(spec, t_end: float, q: int = N_JOINTS) -> tuple[np.ndarray, np.ndarray]:
    """(breaks (nb,), ext (nb, ext_width(q))): the `DisturbanceSpec` as the stepper's
    pieces for an arm of q joints, one per interval between its edges; the same torque as
    `spec.value_at`."""
    breaks = np.array([0.0, *spec.edges(t_end)])
    ext = np.zeros((breaks.size, ext_width(q)))
    for i, b in enumerate(breaks):
        on = spec.value_at(b, q) if spec.shape != "sine" else None
        if on is not None:
            ext[i, :q] = on
        elif spec.start <= b < spec.start + spec.duration:
            ext[i, :q] = spec.vector(q)
            ext[i, q] = 2.0 * np.pi * spec.frequency
            ext[i, q + 1 : 2 * q + 1] = spec._phases(q)
            ext[i, 2 * q + 1] = spec.start
    ext[:, 2 * q + 2], ext[:, 2 * q + 3] = float(spec.on_link), float(spec.on_motor)
    return breaks, np.ascontiguousarray(ext)


def disturbance_on(breaks: np.ndarray, ext: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(q, T): the pieces' torque at `times` (what the compiled loop applies); q from
    the pieces' width."""
    nj = (ext.shape[1] - 4) // 2
    e = ext[np.searchsorted(breaks, times, side="right") - 1]
    omega, t_ref = e[:, nj : nj + 1], e[:, 2 * nj + 1]
    wave = np.where(
        omega == 0.0, 1.0, np.sin(omega * (times - t_ref)[:, None] + e[:, nj + 1 : 2 * nj + 1])
    )
    return (e[:, :nj] * wave).T


def reference_source(q: int = N_JOINTS) -> str:
    """C of `fjr_reference(traj, t, ref)`: q_d and its derivatives 1 to 4 at t (the
    laws' 5q-vector for q joints), in closed form: q0 before the motion, P9 during, qf
    after."""
    poly = np.polynomial.Polynomial(P9)
    nj = q
    lines = [
        "static void fjr_reference(const double* restrict traj, double t, double* restrict r) {",
        f"    const double s = (t - traj[{2 * nj}]) / traj[{2 * nj + 1}];",
        f"    for (int k = 0; k < {reference_size(nj)}; ++k) r[k] = 0.0;",
        f"    if (s <= 0.0) {{ for (int j = 0; j < {nj}; ++j) r[j] = traj[j]; return; }}",
        f"    if (s >= 1.0) {{ for (int j = 0; j < {nj}; ++j) r[j] = traj[{nj} + j]; return; }}",
        "    double scale = 1.0;",
    ]
    for k in range(REFERENCE_DERIVATIVES + 1):
        coefs = poly.deriv(k).coef if k else poly.coef
        horner = "0.0"
        for c in reversed(list(coefs)):
            horner = f"({horner}) * s + {_c(float(c))}"
        lines.append(f"    {{ const double p = {horner};")
        for j in range(nj):
            base = f"traj[{j}] + " if k == 0 else ""
            lines.append(f"      r[{nj * k + j}] = {base}(traj[{nj + j}] - traj[{j}]) * p * scale;")
        lines.append(f"      scale /= traj[{2 * nj + 1}]; }}")
    lines.append("}")
    return "\n".join(lines) + "\n"


#: The C shared by every method: sizes, the evaluation of the loop at (t, x), the
#: disturbance's piece, the bound, the log samples, the reference and the final torque.
_COMMON = r"""
#define W {w}
#define NIN {n_in}
#define NOUT {n_out}
#define NREF {n_ref}
#define NPAR {n_par}
#define NEXT {n_ext}
#define NQ {nq}                /* joints */
#define NX (4 * NQ)           /* the plant's state */
#define LOGW {log_w}
#define EXTW {ext_w}
{layout}

typedef struct {{
    const double* traj; const double* par; const double* breaks; const double* ext;
    long nb; double in[NIN]; double out[NOUT];
    int filled; double t_in; long piece_in;  /* what `in` holds besides x (filled: 1) */
}} fjr_ctx;

/* the loop's inputs at (t, x) with the disturbance of `piece`; the reference, the
   disturbance and the parameters only when t or the piece changed (Newton's iterations
   evaluate the loop again and again at one time) */
static void fjr_inputs(fjr_ctx* c, double t, const double* x, long piece) {{
    for (int i = 0; i < W; ++i) c->in[i] = x[i];
    if (c->filled && c->t_in == t && c->piece_in == piece) return;
    c->filled = 1; c->t_in = t; c->piece_in = piece;
    fjr_reference(c->traj, t, c->in + W);
    const double* e = c->ext + EXTW * piece;
    double v[NQ];
    for (int j = 0; j < NQ; ++j) v[j] = e[j];
    if (e[NQ] != 0.0) {{
        const double wt = e[NQ] * (t - e[2 * NQ + 1]);
        for (int j = 0; j < NQ; ++j) v[j] = e[j] * sin(wt + e[NQ + 1 + j]);
    }}
    for (int j = 0; j < NQ; ++j) {{
        c->in[W + NREF + j] = e[2 * NQ + 2] * v[j];
        c->in[W + NREF + NQ + j] = e[2 * NQ + 3] * v[j];
    }}
    for (int i = 0; i < NPAR; ++i) c->in[W + NREF + NEXT + i] = c->par[i];
}}

/* xdot (and tau) of the closed loop at (t, x), with the disturbance of `piece` */
static void fjr_eval(fjr_ctx* c, double t, const double* x, long piece, double* xdot,
                     double* tau) {{
    fjr_inputs(c, t, x, piece);
    fjr_loop_eval(c->in, c->out);
    for (int i = 0; i < W; ++i) xdot[i] = c->out[i];
    if (tau) for (int j = 0; j < NQ; ++j) tau[j] = c->out[W + j];
}}

/* tau alone at (t, x) (a log sample's): the loop's operations it needs, no others */
static void fjr_torque(fjr_ctx* c, double t, const double* x, long piece, double* tau) {{
    fjr_inputs(c, t, x, piece);
    fjr_loop_tau(c->in, tau);
}}

/* the piece of the disturbance in force at t (breaks[p] <= t < breaks[p + 1]) */
static long fjr_piece(const fjr_ctx* c, double t) {{
    long p = 0;
    while (p + 1 < c->nb && t >= c->breaks[p + 1]) ++p;
    return p;
}}

/* one accepted step (ta, tb] as the log sees it: its ends and what the method's
   interpolant `fjr_interp` needs in between */
typedef struct {{
    double ta, tb; const double* xa; const double* xb; const double* fa; const double* fb;
    const double* poly; double h; int order;
}} fjr_dense;

{interp}

/* log samples k lp (k >= *next, k < m) in [t0, t1) and in (ta, tb] (or [ta, tb] when
   `closed`) of the step `d`, written at column k of the arm's log `lg`; the torque is
   evaluated at the sample. Returns the number of evaluations. */
static long fjr_emit(fjr_ctx* c, double* lg, long m, long* next, double lp,
                     double t0, double t1, const fjr_dense* d, long piece, int closed) {{
    long evals = 0;
    double xs[W], tau[NQ];
    const double eps = 1e-9 * lp, hh = d->tb - d->ta;
    while (*next < m) {{
        const double tk = *next * lp;
        if (tk >= t1 - eps || tk > d->tb + eps) break;
        if (tk < t0 - eps || (!closed && tk <= d->ta + eps && hh > 0.0)) {{ ++*next; continue; }}
        const double* xk = xs;
        if (fabs(tk - d->tb) <= eps) xk = d->xb;
        else if (d->xa && fabs(tk - d->ta) <= eps) xk = d->xa;
        else fjr_interp(d, tk, xs);
        fjr_torque(c, tk, xk, piece, tau); ++evals;
        double* column = lg + *next;  /* signal i at column[i * m] */
        for (int i = 0; i < NX; ++i) column[i * m] = xk[i];
        for (int j = 0; j < NQ; ++j) column[(NX + j) * m] = tau[j];
        ++*next;
    }}
    return evals;
}}

/* the divergence bound (rad, rad/s) holds the plant's state, not the controller's, whose
   estimates are torques that scale with the arm */
static int fjr_bad(const double* x, double bound) {{
    for (int i = 0; i < NX; ++i) if (!(fabs(x[i]) <= bound)) return 1;
    for (int i = NX; i < W; ++i) if (!isfinite(x[i])) return 1;
    return 0;
}}

static double fjr_rms(const double* v, const double* scale) {{
    double sum = 0.0;
    for (int i = 0; i < W; ++i) {{ const double r = v[i] / scale[i]; sum += r * r; }}
    return sqrt(sum / W);
}}

/* the same with the scales' reciprocals */
static double fjr_rms_inv(const double* restrict v, const double* restrict inverse) {{
    double sum = 0.0;
    for (int i = 0; i < W; ++i) {{ const double r = v[i] * inverse[i]; sum += r * r; }}
    return sqrt(sum / W);
}}

/* the reference at n times, as the compiled loop sees it */
void {name}_reference(long n, const double* restrict traj, const double* restrict t,
                      double* restrict out) {{
    for (long i = 0; i < n; ++i) fjr_reference(traj, t[i], out + NREF * i);
}}

/* one arm's advance, by the method (below) */
static long fjr_arm(fjr_ctx* c, double* s, double* lg, long m, double t0, double t1,
                    const double* opt);

/* Advance n arms until their integration covers t1 (or reaches t_end), and write their
   log samples k lp in [t0, t1) (k < m; NaN where none) in place, each arm by the
   method's `fjr_arm`. A step ends exactly at each disturbance edge and at t_end, never at t1: the
   steps do not depend on the update period. Returns the number of derivative
   evaluations. */
long {name}(long n, double t0, double t1, const double* restrict opt,
            const double* restrict traj, long nb, const double* restrict breaks,
            const double* restrict ext, const double* restrict par, double* restrict state,
            long m, double* restrict log) {{
    long total = 0;
    const double lp = opt[4];
    const long first = (long)ceil(t0 / lp - 1e-9);
    long last = (long)ceil(t1 / lp - 1e-9);
    last = last < m ? last : m;
    for (long a = 0; a < n; ++a) {{
        fjr_ctx c = {{traj, par + a * NPAR, breaks, ext, nb}};
        double* s = state + a * STATE_SIZE;
        double* lg = log + a * m * LOGW;
        for (int i = 0; i < LOGW; ++i)
            for (long k = first; k < last; ++k) lg[i * m + k] = NAN;
        if (s[S_FAIL] >= 0.0) continue;
        const long evals = fjr_arm(&c, s, lg, m, t0, t1, opt);
        s[S_EVALS] += evals;
        total += evals;
    }}
    return total;
}}

/* tau of n arms at the time their integration reached (the run's last sample) */
void {name}_tau(long n, const double* restrict traj, long nb, const double* restrict breaks,
                const double* restrict ext, const double* restrict par,
                const double* restrict state, double* restrict out) {{
    for (long a = 0; a < n; ++a) {{
        fjr_ctx c = {{traj, par + a * NPAR, breaks, ext, nb}};
        const double* s = state + a * STATE_SIZE;
        fjr_torque(&c, s[S_T], s + S_X, fjr_piece(&c, s[S_T]), out + NQ * a);
    }}
}}
"""

#: The Runge-Kutta pairs' interpolant: cubic Hermite from the step's ends.
_RK_INTERP = r"""
static void fjr_interp(const fjr_dense* d, double tk, double* xs) {
    const double hh = d->tb - d->ta;
    const double th = (tk - d->ta) / hh, th2 = th * th, th3 = th2 * th;
    const double h00 = 2.0 * th3 - 3.0 * th2 + 1.0, h10 = th3 - 2.0 * th2 + th;
    const double h01 = -2.0 * th3 + 3.0 * th2, h11 = th3 - th2;
    for (int i = 0; i < W; ++i)
        xs[i] = h00 * d->xa[i] + h10 * hh * d->fa[i] + h01 * d->xb[i] + h11 * hh * d->fb[i];
}
"""

#: An explicit FSAL Runge-Kutta pair; {stages} etc. from `_stages_source`.
_RK_DRIVER = r"""
/* one arm: its steps until they cover t1 (or reach t_end), its samples in [t0, t1) */
static long fjr_arm(fjr_ctx* cp, double* s, double* lg, long m, double t0, double t1,
                    const double* opt) {{
    const double rtol = opt[0], atol = opt[1], hmax = opt[2], bound = opt[3], lp = opt[4];
    const double t_end = opt[6];
    fjr_ctx c = *cp;
    const long nb = c.nb;
    const double* breaks = c.breaks;
    double* x = s + S_X;
    double* f = s + S_F;
    long evals = 0, next = (long)ceil(t0 / lp - 1e-9);
    long piece;
    if (s[S_PIECE] < 0.0) {{  /* the start: the derivative at t = S_T */
        piece = fjr_piece(&c, s[S_T]);
        fjr_eval(&c, s[S_T], x, piece, f, 0); ++evals;
        s[S_PIECE] = piece;
        for (int i = 0; i < W; ++i) {{ s[S_XP + i] = x[i]; s[S_FP + i] = f[i]; }}
    }}
    /* the samples of the last step that reach into [t0, t1) */
    fjr_dense last = {{s[S_TP], s[S_T], s + S_XP, x, s + S_FP, f}};
    evals += fjr_emit(&c, lg, m, &next, lp, t0, t1, &last, (long)s[S_PIECE],
                      s[S_TP] >= s[S_T]);
    double {stage_arrays}xn[W], xs[W], tau_n[NQ];
    const double eps_t = 1e-12 * (fabs(t_end) + 1.0);
    while (s[S_T] < t1 - eps_t && s[S_T] < t_end - eps_t) {{
        const double t = s[S_T];
        piece = fjr_piece(&c, t);
        if (s[S_PIECE] != (double)piece) {{
            fjr_eval(&c, t, x, piece, f, 0); ++evals;
            s[S_PIECE] = piece;
        }}
        double stop = t_end;
        if (piece + 1 < nb && breaks[piece + 1] < stop) stop = breaks[piece + 1];
        double hh = s[S_H] < hmax ? s[S_H] : hmax;
        int clipped = 0;
        if (t + hh >= stop - eps_t) {{ hh = stop - t; clipped = 1; }}
{stages}
        norm = sqrt(norm / W);
        if (!(norm <= 1.0)) {{  /* rejected (also a non-finite estimate) */
            const double g = norm == norm ? 0.9 * pow(norm, {exponent}) : 0.2;
            s[S_H] = hh * (g < 0.2 ? 0.2 : g);
            s[S_REJECTS] += 1.0;
            if (!(s[S_H] > 1e-14 * (fabs(t) + 1.0))) {{ s[S_FAIL] = t; break; }}
            continue;
        }}
        s[S_STEPS] += 1.0;
        s[S_TP] = t;
        for (int i = 0; i < W; ++i) {{
            s[S_XP + i] = x[i]; s[S_FP + i] = f[i]; x[i] = xn[i]; f[i] = {last}[i];
        }}
        s[S_T] = tn;
        fjr_dense step = {{t, tn, s + S_XP, x, s + S_FP, f}};
        evals += fjr_emit(&c, lg, m, &next, lp, t0, t1, &step, piece, 0);
        if (fjr_bad(x, bound)) {{ s[S_FAIL] = tn; break; }}
        /* the next step size; a step shortened to reach `stop` keeps the longer one */
        double g = norm > 0.0 ? 0.9 * pow(norm, {exponent}) : 5.0;
        g = g > 5.0 ? 5.0 : g;
        if (!clipped || hh * g > s[S_H]) s[S_H] = hh * g;
    }}
    return evals;
}}
"""

#: "bdf"'s interpolant: the step's polynomial, from the backward differences at its end.
_BDF_INTERP = r"""
static void fjr_interp(const fjr_dense* d, double tk, double* xs) {
    double p = 1.0;
    for (int i = 0; i < W; ++i) xs[i] = d->poly[i];
    for (int j = 1; j <= d->order; ++j) {
        p *= (tk - (d->tb - (j - 1) * d->h)) / (j * d->h);
        for (int i = 0; i < W; ++i) xs[i] += d->poly[j * W + i] * p;
    }
}
"""

#: The numerical differentiation formulas (Shampine and Reichelt 1997, the MATLAB ODE
#: suite's ode15s) in quasi-constant step form, with Newton's method on the exact
#: Jacobian `fjr_loop_jac`. D holds the backward differences of the solution at the
#: current step size (D[0] = x), MAXORD + 3 rows of W.
_BDF_DRIVER = r"""
#define MAXORD {max_order}
#define NEWTON_MAXITER 4  /* Newton iterations before a step is retried with a fresh
                             Jacobian, then halved (Shampine and Reichelt's choice) */
/* the NDF constants: kappa (Klopfenstein-Shampine), gamma_k = sum_{{i<=k}} 1/i,
   alpha_k = (1 - kappa_k) gamma_k, and the error constants kappa_k gamma_k + 1/(k+1) */
static const double fjr_gamma[MAXORD + 1] = {{{gamma}}};
static const double fjr_alpha[MAXORD + 1] = {{{alpha}}};
static const double fjr_error[MAXORD + 2] = {{{error}}};
/* R of `fjr_bdf_r` at factor 1, per order */
static const double fjr_u[MAXORD + 1][MAXORD + 1][MAXORD + 1] = {{{u_tables}}};

/* the Jacobian d xdot / d x at (t, x) (row-major W x W) and xdot there */
static void fjr_jacobian(fjr_ctx* c, double t, const double* x, long piece, double* jac) {{
    fjr_inputs(c, t, x, piece);
    fjr_loop_jac(c->in, c->out, jac);
}}

/* R of the change of step size by `factor` at order k: the differences at the new step
   are (R U)^T D, U = R at factor 1 */
static void fjr_bdf_r(int k, double factor, double r[MAXORD + 1][MAXORD + 1]) {{
    for (int j = 0; j <= k; ++j) r[0][j] = 1.0;
    for (int i = 1; i <= k; ++i) {{
        r[i][0] = 0.0;
        for (int j = 1; j <= k; ++j) r[i][j] = r[i - 1][j] * (i - 1 - factor * j) / i;
    }}
}}

static void fjr_bdf_change(double* restrict d, int k, double factor) {{
    double r[MAXORD + 1][MAXORD + 1], ru[MAXORD + 1][MAXORD + 1];
    double nd[(MAXORD + 1) * W];
    fjr_bdf_r(k, factor, r);
    const double (*u)[MAXORD + 1] = fjr_u[k];  /* R at factor 1 */
    for (int i = 0; i <= k; ++i)
        for (int j = 0; j <= k; ++j) {{
            double sum = 0.0;
            for (int l = 0; l <= k; ++l) sum += r[i][l] * u[l][j];
            ru[i][j] = sum;
        }}
    for (int j = 0; j <= k; ++j)
        for (int i = 0; i < W; ++i) {{
            double sum = 0.0;
            for (int l = 0; l <= k; ++l) sum += ru[l][j] * d[l * W + i];
            nd[j * W + i] = sum;
        }}
    for (int j = 0; j < (k + 1) * W; ++j) d[j] = nd[j];
}}

/* LU factors of a (W x W, in place; the diagonal holds U's reciprocals), partial
   pivoting; 0 if singular */
static int fjr_lu(double* a, double* piv) {{
    for (int k = 0; k < W; ++k) {{
        int p = k;
        for (int i = k + 1; i < W; ++i) if (fabs(a[i * W + k]) > fabs(a[p * W + k])) p = i;
        piv[k] = p;
        if (p != k)
            for (int j = 0; j < W; ++j) {{
                const double tmp = a[k * W + j]; a[k * W + j] = a[p * W + j]; a[p * W + j] = tmp;
            }}
        const double pivot = a[k * W + k];
        if (!(pivot != 0.0) || pivot != pivot) return 0;
        const double inverse = 1.0 / pivot;
        for (int i = k + 1; i < W; ++i) {{
            const double l = a[i * W + k] * inverse;
            a[i * W + k] = l;
            for (int j = k + 1; j < W; ++j) a[i * W + j] -= l * a[k * W + j];
        }}
        a[k * W + k] = inverse;  /* the solves multiply by it */
    }}
    return 1;
}}

static void fjr_lu_solve(const double* restrict a, const double* restrict piv,
                         double* restrict b) {{
    for (int k = 0; k < W; ++k) {{
        const int p = (int)piv[k];
        if (p != k) {{ const double tmp = b[k]; b[k] = b[p]; b[p] = tmp; }}
    }}
    for (int i = 1; i < W; ++i) {{
        double sum = b[i];
        for (int j = 0; j < i; ++j) sum -= a[i * W + j] * b[j];
        b[i] = sum;
    }}
    for (int i = W - 1; i >= 0; --i) {{
        double sum = b[i];
        for (int j = i + 1; j < W; ++j) sum -= a[i * W + j] * b[j];
        b[i] = sum * a[i * W + i];
    }}
}}

/* Newton's method on the step's equation at tn from the prediction yp: y = yp + d with
   c_h f(tn, y) - psi - d = 0 (c_h = h / alpha_k), its steps measured in the error norm
   (`scale`: the reciprocals of atol + rtol |yp|). Returns 1 if it converged. */
static int fjr_newton(fjr_ctx* c, long piece, double tn, const double* yp, double ch,
                      const double* psi, const double* lu, const double* piv,
                      const double* scale, double tol, double* y, double* d, int* iters,
                      long* evals) {{
    double f[W], dy[W], old = 0.0;
    int converged = 0, k;
    for (int i = 0; i < W; ++i) {{ y[i] = yp[i]; d[i] = 0.0; }}
    for (k = 0; k < NEWTON_MAXITER; ++k) {{
        fjr_eval(c, tn, y, piece, f, 0); ++*evals;
        int finite = 1;
        for (int i = 0; i < W; ++i) if (!isfinite(f[i])) finite = 0;
        if (!finite) break;
        for (int i = 0; i < W; ++i) dy[i] = ch * f[i] - psi[i] - d[i];
        fjr_lu_solve(lu, piv, dy);
        const double norm = fjr_rms_inv(dy, scale);
        const double rate = k > 0 ? norm / old : 0.0;
        double left = 1.0;  /* rate^(iterations left) */
        for (int i = k; i < NEWTON_MAXITER; ++i) left *= rate;
        if (k > 0 && (rate >= 1.0 || left / (1.0 - rate) * norm > tol)) break;
        for (int i = 0; i < W; ++i) {{ y[i] += dy[i]; d[i] += dy[i]; }}
        if (norm == 0.0 || (k > 0 && rate / (1.0 - rate) * norm < tol)) {{ converged = 1; break; }}
        old = norm;
    }}
    *iters = k < NEWTON_MAXITER ? k + 1 : NEWTON_MAXITER;
    return converged;
}}

/* the longest step on `piece`: h_max, and in a sinusoid's piece a twentieth of its
   period (a multistep method's error estimate compares the step with its history, and a
   step of about the period, in phase with it, passes it: measured, a 10 Hz sine under
   0.1 s steps ended 0.06 rad off) */
static double fjr_piece_hmax(const fjr_ctx* c, long piece, double hmax) {{
    const double omega = fabs(c->ext[EXTW * piece + NQ]);
    if (omega == 0.0) return hmax;
    const double cap = 2.0 * 3.141592653589793 / omega / 20.0;
    return cap < hmax ? cap : hmax;
}}

/* start (again) at order 1 at t = S_T on `piece`: xdot there, the first step from it
   and a second evaluation (Hairer, Norsett and Wanner, Solving ODEs I, II.4), at most
   h_max and the time to `stop` */
static long fjr_bdf_start(fjr_ctx* c, double* s, long piece, double stop, double rtol,
                          double atol, double hmax) {{
    const double t = s[S_T];
    const double* x = s + S_X;
    double* d = s + S_D;
    double f0[W], f1[W], y1[W], scale[W], df[W];
    fjr_eval(c, t, x, piece, f0, 0);
    for (int i = 0; i < W; ++i) scale[i] = atol + rtol * fabs(x[i]);
    const double d0 = fjr_rms(x, scale), d1 = fjr_rms(f0, scale);
    const double span = stop - t;
    double h0 = d0 < 1e-5 || d1 < 1e-5 ? 1e-6 : 0.01 * d0 / d1;
    if (h0 > span) h0 = span;
    for (int i = 0; i < W; ++i) y1[i] = x[i] + h0 * f0[i];
    fjr_eval(c, t + h0, y1, piece, f1, 0);
    for (int i = 0; i < W; ++i) df[i] = f1[i] - f0[i];
    const double d2 = fjr_rms(df, scale) / h0;
    const double big = d1 > d2 ? d1 : d2;
    double h = big <= 1e-15 ? (h0 * 1e-3 > 1e-6 ? h0 * 1e-3 : 1e-6) : sqrt(0.01 / big);
    if (h > 100.0 * h0) h = 100.0 * h0;
    if (h > span) h = span;
    if (h > hmax) h = hmax;
    for (int j = 0; j < (MAXORD + 3) * W; ++j) d[j] = 0.0;
    for (int i = 0; i < W; ++i) {{ d[i] = x[i]; d[W + i] = h * f0[i]; }}
    s[S_H] = h; s[S_ORDER] = 1.0; s[S_NEQ] = 0.0; s[S_LU] = 0.0; s[S_PIECE] = piece;
    return 2;
}}

/* One accepted step of the arm `s` (rejected tries retried inside, smaller), ending at
   `stop` at the latest. Returns 1, or 0 if the step size underflowed. */
static int fjr_bdf_step(fjr_ctx* c, double* s, long piece, double stop, double rtol,
                        double atol, double hmax, double ntol, double eps_t, long* evals) {{
    double* d = s + S_D;
    double* jac = s + S_J;
    double* lu = s + S_LUF;
    double* piv = s + S_PIV;
    int k = (int)s[S_ORDER];
    const double t = s[S_T];
    const double min_step = 10.0 * fabs(nextafter(t, INFINITY) - t);
    double h = s[S_H];
    if (h > hmax) {{ fjr_bdf_change(d, k, hmax / h); h = hmax; s[S_NEQ] = 0.0; s[S_LU] = 0.0; }}
    else if (h < min_step) {{
        fjr_bdf_change(d, k, min_step / h); h = min_step; s[S_NEQ] = 0.0; s[S_LU] = 0.0;
    }}
    int fresh = 0;  /* the Jacobian is of this step's prediction */
    double yp[W], psi[W], scale[W], y[W], dd[W];
    int iters = 0;
    for (;;) {{
        if (h < min_step) return 0;
        double tn = t + h;
        if (tn >= stop - eps_t) {{
            tn = stop;
            fjr_bdf_change(d, k, (tn - t) / h);
            s[S_NEQ] = 0.0; s[S_LU] = 0.0;
        }}
        h = tn - t;
        for (int i = 0; i < W; ++i) {{
            double sum = 0.0, acc = 0.0;
            for (int j = 0; j <= k; ++j) sum += d[j * W + i];
            for (int j = 1; j <= k; ++j) acc += fjr_gamma[j] * d[j * W + i];
            yp[i] = sum; psi[i] = acc / fjr_alpha[k];
            scale[i] = 1.0 / (atol + rtol * fabs(sum));
        }}
        const double ch = h / fjr_alpha[k];
        int converged = 0;
        for (;;) {{
            if (s[S_LU] != ch) {{  /* the Newton matrix I - ch J, factored */
                for (int i = 0; i < W * W; ++i) lu[i] = -ch * jac[i];
                for (int i = 0; i < W; ++i) lu[i * W + i] += 1.0;
                s[S_LUS] += 1.0;
                s[S_LU] = fjr_lu(lu, piv) ? ch : 0.0;
            }}
            if (s[S_LU] == ch)
                converged = fjr_newton(c, piece, tn, yp, ch, psi, lu, piv, scale, ntol, y, dd,
                                       &iters, evals);
            if (converged || fresh) break;
            fjr_jacobian(c, tn, yp, piece, jac);
            s[S_JACS] += 1.0;
            fresh = 1;
            s[S_LU] = 0.0;
        }}
        if (!converged) {{
            h *= 0.5; fjr_bdf_change(d, k, 0.5); s[S_NEQ] = 0.0; s[S_LU] = 0.0;
            s[S_REJECTS] += 1.0;
            continue;
        }}
        const double safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + iters);
        for (int i = 0; i < W; ++i) scale[i] = atol + rtol * fabs(y[i]);
        double err[W];
        for (int i = 0; i < W; ++i) err[i] = fjr_error[k] * dd[i];
        const double norm = fjr_rms(err, scale);
        if (norm > 1.0) {{
            double g = safety * pow(norm, -1.0 / (k + 1));
            g = g < 0.2 ? 0.2 : g;
            h *= g; fjr_bdf_change(d, k, g); s[S_NEQ] = 0.0; s[S_LU] = 0.0;
            s[S_REJECTS] += 1.0;
            continue;
        }}
        /* accepted: the differences at tn (D^(j+1) = D^j - D^j before; dd = D^(k+1)) */
        s[S_STEPS] += 1.0;
        s[S_NEQ] += 1.0;
        s[S_T] = tn;
        for (int i = 0; i < W; ++i) {{
            s[S_X + i] = y[i];
            d[(k + 2) * W + i] = dd[i] - d[(k + 1) * W + i];
            d[(k + 1) * W + i] = dd[i];
        }}
        for (int j = k; j >= 0; --j)
            for (int i = 0; i < W; ++i) d[j * W + i] += d[(j + 1) * W + i];
        /* the step's polynomial, for its log samples (before the next change of h) */
        s[S_DTA] = t; s[S_DH] = h; s[S_DK] = k; s[S_DPIECE] = piece;
        for (int j = 0; j < (k + 1) * W; ++j) s[S_DPOLY + j] = d[j];
        s[S_H] = h;
        if (s[S_NEQ] < k + 1) return 1;
        /* after k + 1 equal steps: the order (k - 1, k or k + 1) that allows the longest
           next step */
        double em = INFINITY, ep = INFINITY;
        if (k > 1) {{
            for (int i = 0; i < W; ++i) err[i] = fjr_error[k - 1] * d[k * W + i];
            em = fjr_rms(err, scale);
        }}
        if (k < MAXORD) {{
            for (int i = 0; i < W; ++i) err[i] = fjr_error[k + 1] * d[(k + 2) * W + i];
            ep = fjr_rms(err, scale);
        }}
        const double fm = pow(em, -1.0 / k), f0 = pow(norm, -1.0 / (k + 1));
        const double fp = pow(ep, -1.0 / (k + 2));
        double best = fm;  /* the first of the largest, in the order k - 1, k, k + 1 */
        int dk = -1;
        if (f0 > best) {{ best = f0; dk = 0; }}
        if (fp > best) {{ best = fp; dk = 1; }}
        k += dk;
        s[S_ORDER] = k;
        double g = safety * best;
        g = g > 10.0 ? 10.0 : g;
        s[S_H] = h * g;
        fjr_bdf_change(d, k, g);
        s[S_NEQ] = 0.0; s[S_LU] = 0.0;
        return 1;
    }}
}}

/* one arm: its steps until they cover t1 (or reach t_end), its samples in [t0, t1) */
static long fjr_arm(fjr_ctx* c, double* s, double* lg, long m, double t0, double t1,
                    const double* opt) {{
    const double rtol = opt[0], atol = opt[1], hmax = opt[2], bound = opt[3], lp = opt[4];
    const double t_end = opt[6];
    /* Newton's tolerance, in the error test's norm (whose bound is 1): 0.03, not below
       rounding (ode15s tightens it to sqrt(rtol) for small rtol; measured on the five
       plants at rtol 1e-8, that spends 20 % more evaluations and twice the Jacobians for
       a worst error of 2.9e-8 rad against 3.1e-8) */
    const double ntol0 = 10.0 * 2.220446049250313e-16 / rtol;
    const double ntol = ntol0 > 0.03 ? ntol0 : 0.03;
    const double eps_t = 1e-12 * (fabs(t_end) + 1.0);
    long evals = 0, next = (long)ceil(t0 / lp - 1e-9);
    if (s[S_PIECE] < 0.0) {{  /* the start: the Jacobian, the first step, the t = S_T sample */
        const long piece = fjr_piece(c, s[S_T]);
        double stop = t_end;
        if (piece + 1 < c->nb && c->breaks[piece + 1] < stop) stop = c->breaks[piece + 1];
        fjr_jacobian(c, s[S_T], s + S_X, piece, s + S_J);
        s[S_JACS] += 1.0;
        evals += fjr_bdf_start(c, s, piece, stop, rtol, atol, fjr_piece_hmax(c, piece, hmax));
        s[S_DTA] = s[S_T]; s[S_DH] = 0.0; s[S_DK] = 0.0; s[S_DPIECE] = piece;
        for (int i = 0; i < W; ++i) s[S_DPOLY + i] = s[S_X + i];
    }}
    /* the samples of the last step that reach into [t0, t1) */
    const double* x = s + S_X;
    fjr_dense last = {{s[S_DTA], s[S_T], 0, x, 0, 0, s + S_DPOLY, s[S_DH], (int)s[S_DK]}};
    evals += fjr_emit(c, lg, m, &next, lp, t0, t1, &last, (long)s[S_DPIECE],
                      s[S_DTA] >= s[S_T]);
    while (s[S_T] < t1 - eps_t && s[S_T] < t_end - eps_t) {{
        const double t = s[S_T];
        const long piece = fjr_piece(c, t);
        double stop = t_end;
        if (piece + 1 < c->nb && c->breaks[piece + 1] < stop) stop = c->breaks[piece + 1];
        const double cap = fjr_piece_hmax(c, piece, hmax);
        if (s[S_PIECE] != (double)piece)  /* a disturbance edge: the history ends */
            evals += fjr_bdf_start(c, s, piece, stop, rtol, atol, cap);
        if (!fjr_bdf_step(c, s, piece, stop, rtol, atol, cap, ntol, eps_t, &evals)) {{
            s[S_FAIL] = t;
            break;
        }}
        fjr_dense step = {{t, s[S_T], 0, x, 0, 0, s + S_DPOLY, s[S_DH], (int)s[S_DK]}};
        evals += fjr_emit(c, lg, m, &next, lp, t0, t1, &step, piece, 0);
        if (fjr_bad(x, bound)) {{ s[S_FAIL] = s[S_T]; break; }}
    }}
    return evals;
}}
"""

#: Explicit FSAL Runge-Kutta pairs: nodes c, rows of A (the last row is b, at c = 1),
#: the error weights e = b - b_hat, and the order of the error estimate.
TABLEAUX = {
    "bs3": {  # Bogacki-Shampine 3(2), Drake's runge_kutta3
        "c": (0.0, 0.5, 0.75, 1.0),
        "a": ((0.5,), (0.0, 0.75), (2 / 9, 1 / 3, 4 / 9)),
        "e": (-5 / 72, 1 / 12, 1 / 9, -1 / 8),
        "order": 2,
    },
    "dp5": {  # Dormand-Prince 5(4)
        "c": (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0),
        "a": (
            (1 / 5,),
            (3 / 40, 9 / 40),
            (44 / 45, -56 / 15, 32 / 9),
            (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
            (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
            (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
        ),
        "e": (
            71 / 57600,
            0.0,
            -71 / 16695,
            71 / 1920,
            -17253 / 339200,
            22 / 525,
            -1 / 40,
        ),
        "order": 4,
    },
}
#: The integrators of the compiled stepper (module docstring), a scenario's `fused.method`.
METHODS = FUSED_METHODS
assert set(METHODS) == {*TABLEAUX, "bdf"}


def layout(width: int, method: str = "bs3") -> dict[str, tuple[int, int]]:
    """The entries of one arm's integrator state: name -> (offset, length), the driver's
    S_<name> macros. Every method starts with T (the time reached) and X (x there)."""
    w = width
    common = [("T", 1), ("X", w)]
    if method == "bdf":
        k = BDF_MAX_ORDER
        fields = [("H", 1), ("PIECE", 1), ("FAIL", 1), ("STEPS", 1), ("REJECTS", 1),
                  ("EVALS", 1), ("ORDER", 1), ("NEQ", 1), ("LU", 1), ("JACS", 1), ("LUS", 1),
                  ("D", (k + 3) * w), ("J", w * w), ("LUF", w * w), ("PIV", w), ("DTA", 1),
                  ("DH", 1), ("DK", 1), ("DPIECE", 1), ("DPOLY", (k + 1) * w)]  # fmt: skip
    elif method in TABLEAUX:
        fields = [("F", w), ("TP", 1), ("XP", w), ("FP", w), ("H", 1), ("PIECE", 1),
                  ("FAIL", 1), ("STEPS", 1), ("REJECTS", 1), ("EVALS", 1)]  # fmt: skip
    else:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    out, offset = {}, 0
    for name, size in common + fields:
        out[name] = (offset, size)
        offset += size
    out["SIZE"] = (offset, 0)
    return out


def state_size(width: int, method: str = "bs3") -> int:
    """Entries of one arm's integrator state (the driver's STATE_SIZE)."""
    return layout(width, method)["SIZE"][0]


#: Offsets in an arm's integrator state that every method shares.
S_T, S_X = 0, 1


def s_index(width: int, method: str = "bs3") -> dict[str, int]:
    """Offsets of the scalar entries Python reads (h, piece, fail, the counts)."""
    lay = layout(width, method)
    names = ["h", "piece", "fail", "steps", "rejects", "evals"]
    if method == "bdf":
        names += ["order", "jacs", "lus"]
    return {name: lay[name.upper()][0] for name in names}


def _layout_macros(width: int, method: str) -> str:
    lay = layout(width, method)
    lines = [f"#define S_{name} {offset}" for name, (offset, _) in lay.items() if name != "SIZE"]
    lines.append(f"#define STATE_SIZE {lay['SIZE'][0]}")
    return "\n".join(lines)


def _stages_source(method: str) -> dict:
    """The C of one step of `method` (format fields of the driver)."""
    tab = TABLEAUX[method]
    stages = len(tab["c"])
    names = ["f"] + [f"k{j}" for j in range(1, stages)]
    lines = []
    for s, row in enumerate(tab["a"], start=1):
        terms = " + ".join(f"{_c(a)} * {names[j]}[i]" for j, a in enumerate(row) if a != 0.0)
        last = s == stages - 1
        target = "xn" if last else "xs"
        lines.append(
            f"            for (int i = 0; i < W; ++i) {target}[i] = x[i] + hh * ({terms});"
        )
        if last:
            lines.append("            const double tn = clipped ? stop : t + hh;")
            lines.append(f"            fjr_eval(&c, tn, xn, piece, {names[s]}, tau_n);")
        else:
            lines.append(
                f"            fjr_eval(&c, t + {_c(tab['c'][s])} * hh, xs, piece, {names[s]}, 0);"
            )
    lines.append(f"            evals += {stages - 1};")
    lines.append("            double norm = 0.0;")
    lines.append("            for (int i = 0; i < W; ++i) {")
    err = " + ".join(f"{_c(e)} * {names[j]}[i]" for j, e in enumerate(tab["e"]) if e != 0.0)
    lines.append(f"                const double e = hh * ({err});")
    lines.append(
        "                const double ax = fabs(x[i]) > fabs(xn[i]) ? fabs(x[i]) : fabs(xn[i]);"
    )
    lines.append("                const double sc = e / (atol + rtol * ax);")
    lines.append("                norm += sc * sc;")
    lines.append("            }")
    return {
        "stages": "\n".join(lines),
        "stage_arrays": "".join(f"{n}[W], " for n in names[1:]),
        "exponent": _c(-1.0 / (tab["order"] + 1)),
        "last": names[-1],
    }


def _bdf_constants() -> dict:
    """The NDF's constants (Shampine and Reichelt's kappa; gamma, alpha, error constants)."""
    k = BDF_MAX_ORDER
    kappa = np.array([0.0, -0.1850, -1 / 9, -0.0823, -0.0415, 0.0])
    gamma = np.hstack((0.0, np.cumsum(1.0 / np.arange(1, k + 1))))
    alpha = (1.0 - kappa) * gamma
    error = kappa * gamma + 1.0 / np.arange(1, k + 2)

    def text(values):
        return ", ".join(_c(float(v)) for v in values)

    tables = []
    for order in range(k + 1):  # R(order, 1) of the driver's fjr_bdf_r, zero-padded
        r = np.zeros((k + 1, k + 1))
        r[0, : order + 1] = 1.0
        for i in range(1, order + 1):
            for j in range(1, order + 1):
                r[i, j] = r[i - 1, j] * (i - 1 - 1.0 * j) / i
        tables.append("{" + ", ".join("{" + text(row) + "}" for row in r) + "}")
    return {
        "max_order": k,
        "gamma": text(gamma),
        "alpha": text(alpha),
        "error": text(error),
        "u_tables": ", ".join(tables),
    }


class Stepper:
    """The compiled stepper of one controller: `advance` and `tau` on caller-owned arrays."""

    def __init__(
        self, lib_path, width: int, name: str, method: str = "bs3", joints: int = N_JOINTS
    ) -> None:
        self.path = lib_path
        self.width = width  # w: entries of the loop's state per arm
        self.method = method
        self.joints = joints  # q: the arm's joints
        self.state_size = state_size(width, method)
        self.index = s_index(width, method)
        self._lib = load_library(lib_path)
        dp = ctypes.POINTER(ctypes.c_double)
        self._dp = dp
        self._advance = self._lib[name]
        self._advance.restype = ctypes.c_long
        self._advance.argtypes = [
            ctypes.c_long, ctypes.c_double, ctypes.c_double, dp, dp, ctypes.c_long, dp, dp,
            dp, dp, ctypes.c_long, dp,
        ]  # fmt: skip
        self._tau = self._lib[name + "_tau"]
        self._tau.restype = None
        self._tau.argtypes = [ctypes.c_long, dp, ctypes.c_long, dp, dp, dp, dp, dp]
        self._reference = self._lib[name + "_reference"]
        self._reference.restype = None
        self._reference.argtypes = [ctypes.c_long, dp, dp, dp]

    def initial_state(self, x0: np.ndarray, h_init: float) -> np.ndarray:
        """(n, state_size): the integrators of n arms at t = 0 in the loop states x0 (n, w)."""
        x0 = np.atleast_2d(np.asarray(x0, float))
        state = np.zeros((x0.shape[0], self.state_size))
        w = self.width
        state[:, S_X : S_X + w] = x0
        if self.method in TABLEAUX:  # the last step's start: the start
            xp = layout(w, self.method)["XP"][0]
            state[:, xp : xp + w] = x0
        state[:, self.index["h"]] = h_init
        state[:, self.index["piece"]] = -1.0
        state[:, self.index["fail"]] = -1.0
        return state

    def bind(self, options, traj, breaks, ext, params, state, log):
        """A callable (t0, t1) -> evaluations that advances every arm of `state` in place
        and writes `log`; the arrays must stay alive and keep their shapes."""
        arrays = [options, traj, breaks, ext, params, state, log]
        for a in arrays:
            if not (a.flags.c_contiguous and a.dtype == np.float64):
                raise ValueError("the stepper needs C-contiguous float64 arrays")
        n = params.shape[0]
        if options.shape != (N_OPTIONS,):
            raise ValueError(f"options must hold {N_OPTIONS} entries")
        log_w, ext_w = log_width(self.joints), ext_width(self.joints)
        if state.shape != (n, self.state_size) or log.shape[:2] != (n, log_w):
            raise ValueError(f"state must be (n, state_size) and log (n, {log_w}, m)")
        if breaks.shape != (ext.shape[0],) or ext.shape[1:] != (ext_w,):
            raise ValueError(f"breaks (nb,) and ext (nb, {ext_w}): one row per piece")
        p = [a.ctypes.data_as(self._dp) for a in arrays]
        nb, m, fn = ext.shape[0], log.shape[2], self._advance

        def advance(t0: float, t1: float) -> int:
            return fn(n, t0, t1, p[0], p[1], nb, p[2], p[3], p[4], p[5], m, p[6])

        advance.keepalive = arrays
        return advance

    def reference(self, traj, times) -> np.ndarray:
        """(5q, T): the reference at `times`, from the same compiled code as the loop's."""
        traj = np.ascontiguousarray(traj, float)
        times = np.ascontiguousarray(times, float)
        out = np.zeros((times.size, reference_size(self.joints)))
        dp = self._dp
        self._reference(
            times.size, traj.ctypes.data_as(dp), times.ctypes.data_as(dp), out.ctypes.data_as(dp)
        )
        return out.T

    def tau(self, traj, breaks, ext, params, state) -> np.ndarray:
        """(n, q): each arm's torque at the time its integration reached."""
        n = params.shape[0]
        out = np.zeros((n, self.joints))
        arrays = [np.ascontiguousarray(a, float) for a in (traj, breaks, ext, params, state)]
        p = [a.ctypes.data_as(self._dp) for a in arrays]
        self._tau(n, p[0], ext.shape[0], p[1], p[2], p[3], p[4], out.ctypes.data_as(self._dp))
        return out


_CACHE: dict[str, Stepper] = {}


def _needed(tape, outputs) -> list[int]:
    """The indices of the tape's lines that `outputs` depend on, in order."""
    index = {name: i for i, (name, _, _) in enumerate(tape.ops)}
    needed = set()
    todo = [y.name for y in outputs if isinstance(y, Sym)]
    while todo:
        name = todo.pop()
        i = index.get(name)  # inputs have no line
        if i is None or i in needed:
            continue
        needed.add(i)
        todo.extend(a for a in tape.ops[i][2] if isinstance(a, str))
    return sorted(needed)


#: The traced Jacobian's size (the loop's operations x its state width) above which "bdf"
#: takes forward differences of the compiled loop instead: the paper's arm's proposed law
#: is 1,006 x 8 (traced: exact, and cheap to compile); the Panda's is 44,012 x 28, whose
#: traced Jacobian made a 35.8 MB C file that gcc had not compiled after 24 minutes (load
#: 25), where the differences cost 28 loop evaluations per Jacobian.
TRACED_JACOBIAN_LIMIT = 200_000


def _loop_source(controller, nominal, constants, gain, jacobian: bool) -> tuple[str, int, int]:
    """C of `fjr_loop_eval(in, out)` (the traced loop) and, with `jacobian`, of
    `fjr_loop_jac(in, out, jac)` (the same, and d xdot / d x, row-major, w x w for the
    arm's loop state); the loop's state width w and its number of inputs."""
    tape, outputs = loop_tape(controller, nominal, constants, gain)
    q = n_joints(nominal)
    width = 4 * q + controller_state_size(controller, q)
    stores = [f"out[{k}] = {_c(y)};" for k, y in enumerate(outputs)]
    body = "\n    ".join(tape.lines + stores)
    torque = outputs[width:]
    needed = [tape.lines[i] for i in _needed(tape, torque)]
    tau_body = "\n    ".join(needed + [f"tau[{k}] = {_c(y)};" for k, y in enumerate(torque)])
    src = (
        "static void fjr_loop_eval(const double* restrict in, double* restrict out) {\n"
        f"    {body}\n}}\n"
        "static void fjr_loop_tau(const double* restrict in, double* restrict tau) {\n"
        f"    {tau_body}\n}}\n"
    )
    if jacobian and len(tape.lines) * width > TRACED_JACOBIAN_LIMIT:
        # forward differences of the compiled loop, one column per state entry, each step
        # relative to the entry's size (sqrt of the rounding unit): Newton needs the
        # Jacobian only to converge, the step's error test uses the loop itself
        n_in, n_out = tape.n_inputs, len(outputs)
        src += (
            "static void fjr_loop_jac(const double* restrict in, double* restrict out,\n"
            "                         double* restrict jac) {\n"
            f"    double probe[{n_in}], moved[{n_out}];\n"
            "    fjr_loop_eval(in, out);\n"
            f"    for (int i = 0; i < {n_in}; ++i) probe[i] = in[i];\n"
            f"    for (int j = 0; j < {width}; ++j) {{\n"
            "        const double h = 1.4901161193847656e-08 * (fabs(in[j]) + 1.0);\n"
            "        probe[j] = in[j] + h;\n"
            "        fjr_loop_eval(probe, moved);\n"
            f"        for (int i = 0; i < {width}; ++i)\n"
            f"            jac[i * {width} + j] = (moved[i] - out[i]) / h;\n"
            "        probe[j] = in[j];\n"
            "    }\n}\n"
        )
    elif jacobian:
        rows = tangents(tape, outputs[:width], width)
        jac = [
            f"jac[{i * width + j}] = {_c(v)};" for i, r in enumerate(rows) for j, v in enumerate(r)
        ]
        body = "\n    ".join(tape.lines + stores + jac)
        src += (
            "static void fjr_loop_jac(const double* restrict in, double* restrict out,\n"
            f"                         double* restrict jac) {{\n    {body}\n}}\n"
        )
    return src, width, tape.n_inputs


def stepper_function(
    controller: str, nominal: ArmParams, constants, gain: HinfGain | None, method: str = "bs3"
) -> Stepper:
    """The compiled stepper of the closed loop `functions.loop_tape(...)` under the
    integrator `method` (`METHODS`), cached."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    # repr of the (dataclass) inputs: the in-process key, cheaper than `cache_key`'s JSON
    arm = nominal.key() if hasattr(nominal, "key") else nominal
    key = repr((controller, arm, constants, method))
    if gain is not None:
        key += gain.P.tobytes().hex() + gain.dtd_inv.tobytes().hex()
    if key in _CACHE:
        return _CACHE[key]
    loop, width, n_in = _loop_source(controller, nominal, constants, gain, method == "bdf")
    q = n_joints(nominal)
    name = "fjr_stepper"
    fields = dict(
        w=width,
        nq=q,
        n_in=n_in,
        n_out=width + q,
        n_ref=reference_size(q),
        n_par=n_in - width - reference_size(q) - 2 * q,
        n_ext=2 * q,
        log_w=log_width(q),
        ext_w=ext_width(q),
        name=name,
        layout=_layout_macros(width, method),
    )
    if method == "bdf":
        fields["interp"] = _BDF_INTERP
        driver = _BDF_DRIVER.format(**fields, **_bdf_constants())
    else:
        fields["interp"] = _RK_INTERP
        driver = _RK_DRIVER.format(**fields, **_stages_source(method))
    src = "#include <math.h>\n" + loop + reference_source(q) + _COMMON.format(**fields) + driver
    _CACHE[key] = Stepper(build_library(src, name), width, name, method, q)
    return _CACHE[key]
