"""The closed loop advanced by compiled code: an error-controlled Runge-Kutta in C.

`stepper_function` compiles, into one C library, the traced closed loop of
`functions.loop_tape` (the same pure functions, operation by operation), the
reference trajectory in closed form, and an integrator that advances N arms
over an interval [t0, t1]. `systems.fused.SteppedArmLoop` calls it from a
periodic discrete update of a Drake system, so the Python callbacks are one
per update period instead of two per derivative evaluation.

The integrator is an explicit FSAL Runge-Kutta pair (`TABLEAUX`):
Bogacki-Shampine 3(2) (the scheme of Drake's `runge_kutta3`, three new
evaluations per step) or Dormand-Prince 5(4) (six), with its own step-size
control per arm, on the error norm

    sqrt(mean_i (err_i / (atol + rtol max(|x_i|, |x_new_i|)))^2) <= 1,

a step never crossing a disturbance edge (a pulse's or a sinusoid's ends; a
sinusoid is evaluated in closed form inside its piece), and the 1 ms log
samples by cubic Hermite interpolation of each accepted step (from the
states and derivatives at its ends; bs3's own continuous extension), the
torque evaluated at the interpolated state. Each arm is integrated on its
own, with its own steps, so an arm's numbers do not depend on which arms
share its batch (the batched sweeps rely on it). An arm whose state leaves
`bound` (or is not finite) stops; its failure time is kept in its state and
its later samples are NaN.

Layouts, for arms of q joints (the paper's: q = 2; w = 4q + nz, the loop's state: x and
the controller's own state z):

  options  [rtol, atol, h_max, bound, log_period, h_init, t_end]
  traj     [q0 (q), qf (q), t0, duration]           (`TrajectorySpec`)
  breaks   (nb,) starts of the disturbance's pieces (breaks[0] = 0);
  ext      (nb, 2q + 4) the disturbance on [breaks[i], breaks[i + 1]):
           [a_1 .. a_q, omega, phi_1 .. phi_q, t_ref, link, motor]: the torque a_j when
           omega = 0, else a_j sin(omega (t - t_ref) + phi_j), applied on the link side
           times `link` and on the motor side times `motor` (1 or 0: the loop's tau_ext
           and tau_motor, `disturbance.side`) (`disturbance_pieces`)
  params   (n, P): the true plants' parameters (`codegen.functions.param_count`)
  state    (n, 8 + 4 w): per arm the time reached, x and xdot there, the same at the
           start of the last step (for the log samples it covers), the step size to
           try next, the piece of xdot, the failure time (< 0: running), and the
           counts of accepted steps, rejected steps and derivative evaluations
  log      (n, m, 5q): x[:4q] and tau at the log times k * log_period in [t0, t1)

The steps end at the disturbance edges and at t_end only, never at the update
period: a call advances each arm until its last step covers t1, and the next
call first writes the samples of that step beyond t1. So the numbers depend
neither on the period nor on the batch.
"""

from __future__ import annotations

import ctypes

import numpy as np

from fjr_drake.codegen.functions import controller_state_size, loop_tape
from fjr_drake.codegen.tape import _c, build_library, load_library
from fjr_drake.laws.backstepping import HinfGain
from fjr_drake.laws.reference import REFERENCE_DERIVATIVES, reference_size
from fjr_drake.model.dynamics import n_joints
from fjr_drake.model.params import ArmParams
from fjr_drake.scenario.signals import P9

__all__ = [
    "EXT_WIDTH",
    "LOG_WIDTH",
    "N_OPTIONS",
    "Stepper",
    "disturbance_on",
    "disturbance_pieces",
    "ext_width",
    "log_width",
    "reference_source",
    "state_size",
    "stepper_function",
]

#: Entries of one log sample of the paper's arm: x[:8] and tau (2) (q joints: `log_width`).
LOG_WIDTH = 10
N_OPTIONS = 7
#: Entries of one disturbance piece of the paper's arm (`ext`): [a1, a2, omega, phi1, phi2,
#: t_ref, link, motor] (q joints: `ext_width`).
EXT_WIDTH = 8


def log_width(q: int) -> int:
    """Entries of one log sample of an arm of q joints: x (4q) and tau (q)."""
    return 5 * q


def ext_width(q: int) -> int:
    """Entries of one disturbance piece for q joints: q amplitudes, omega, q phases, t_ref,
    and the link and motor factors."""
    return 2 * q + 4


def disturbance_pieces(spec, t_end: float, q: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(breaks (nb,), ext (nb, ext_width(q))): the `DisturbanceSpec` as the stepper's
    pieces, one per interval between its edges; the same torque as `spec.value_at`."""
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
    """(q, T): the pieces' torque at `times` (what the compiled loop applies)."""
    q = (ext.shape[1] - 4) // 2
    e = ext[np.searchsorted(breaks, times, side="right") - 1]
    omega = e[:, q : q + 1]
    wave = np.where(
        omega == 0.0,
        1.0,
        np.sin(omega * (times - e[:, 2 * q + 1])[:, None] + e[:, q + 1 : 2 * q + 1]),
    )
    return (e[:, :q] * wave).T


def reference_source(q: int = 2) -> str:
    """C of `fjr_reference(traj, t, ref)`: q_d and its derivatives 1 to 4 at t (the
    laws' 5q-vector for q joints), in closed form: q0 before the motion, P9 during, qf
    after."""
    poly = np.polynomial.Polynomial(P9)
    t0, duration = 2 * q, 2 * q + 1
    first = " ".join(f"r[{j}] = traj[{j}];" for j in range(q))
    last = " ".join(f"r[{j}] = traj[{q + j}];" for j in range(q))
    lines = [
        "static void fjr_reference(const double* restrict traj, double t, double* restrict r) {",
        f"    const double s = (t - traj[{t0}]) / traj[{duration}];",
        f"    for (int k = 0; k < {reference_size(q)}; ++k) r[k] = 0.0;",
        f"    if (s <= 0.0) {{ {first} return; }}",
        f"    if (s >= 1.0) {{ {last} return; }}",
        "    double scale = 1.0;",
    ]
    for k in range(REFERENCE_DERIVATIVES + 1):
        coefs = poly.deriv(k).coef if k else poly.coef
        horner = "0.0"
        for c in reversed(list(coefs)):
            horner = f"({horner}) * s + {_c(float(c))}"
        lines.append(f"    {{ const double p = {horner};")
        for j in range(q):
            base = f"traj[{j}] + " if k == 0 else ""
            lines.append(f"      r[{q * k + j}] = {base}(traj[{q + j}] - traj[{j}]) * p * scale;")
        lines.append(f"      scale /= traj[{duration}]; }}")
    lines.append("}")
    return "\n".join(lines) + "\n"


_DRIVER = r"""
#define W {w}
#define NQ {nq}                /* joints */
#define NX (4 * NQ)           /* the plant's state */
#define NIN {n_in}
#define NOUT {n_out}
#define NREF {n_ref}
#define NPAR {n_par}
#define NEXT {n_ext}
#define LOGW {log_w}          /* a log sample: the plant's state (NX) and tau (NQ) */
#define EXTW {ext_w}
/* the state of one arm's integrator (STATE_SIZE entries) */
#define S_T 0                 /* time reached */
#define S_X 1                 /* x at S_T (W) */
#define S_F (1 + W)           /* xdot at S_T on piece S_PIECE (W) */
#define S_TP (1 + 2 * W)      /* start of the last step */
#define S_XP (2 + 2 * W)      /* x there (W) */
#define S_FP (2 + 3 * W)      /* xdot there (W) */
#define S_H (2 + 4 * W)       /* the step size to try next */
#define S_PIECE (3 + 4 * W)   /* the disturbance piece of S_F; < 0: not evaluated yet */
#define S_FAIL (4 + 4 * W)    /* the failure time; < 0: running */
#define S_STEPS (5 + 4 * W)   /* accepted steps */
#define S_REJECTS (6 + 4 * W) /* rejected steps */
#define S_EVALS (7 + 4 * W)   /* derivative evaluations */
#define STATE_SIZE (8 + 4 * W)

typedef struct {{
    const double* traj; const double* par; const double* breaks; const double* ext;
    long nb; double in[NIN]; double out[NOUT];
}} fjr_ctx;

/* xdot (and tau) of the closed loop at (t, x), with the disturbance of `piece` */
static void fjr_eval(fjr_ctx* c, double t, const double* x, long piece, double* xdot,
                     double* tau) {{
    for (int i = 0; i < W; ++i) c->in[i] = x[i];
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
    fjr_loop_eval(c->in, c->out);
    for (int i = 0; i < W; ++i) xdot[i] = c->out[i];
    if (tau) {{ for (int j = 0; j < NQ; ++j) tau[j] = c->out[W + j]; }}
}}

/* the piece of the disturbance in force at t (breaks[p] <= t < breaks[p + 1]) */
static long fjr_piece(const fjr_ctx* c, double t) {{
    long p = 0;
    while (p + 1 < c->nb && t >= c->breaks[p + 1]) ++p;
    return p;
}}

/* log samples k lp in [t0, t1) and in (ta, tb] (or [ta, tb] when `closed`) of the step
   (ta, xa, fa) -> (tb, xb, fb), by cubic Hermite interpolation; the torque is evaluated
   at the sample. Returns the number of evaluations. */
static long fjr_emit(fjr_ctx* c, double* lg, long m, long* logged, long* next, double lp,
                     double t0, double t1, double ta, const double* xa, const double* fa,
                     double tb, const double* xb, const double* fb, long piece, int closed) {{
    long evals = 0;
    double xs[W], xdot[W], tau[NQ];
    const double eps = 1e-9 * lp, hh = tb - ta;
    while (*logged < m) {{
        const double tk = *next * lp;
        if (tk >= t1 - eps || tk > tb + eps) break;
        if (tk < t0 - eps || (!closed && tk <= ta + eps && hh > 0.0)) {{ ++*next; continue; }}
        const double* xk = xs;
        if (fabs(tk - tb) <= eps) xk = xb;
        else if (fabs(tk - ta) <= eps) xk = xa;
        else {{
            const double th = (tk - ta) / hh, th2 = th * th, th3 = th2 * th;
            const double h00 = 2.0 * th3 - 3.0 * th2 + 1.0, h10 = th3 - 2.0 * th2 + th;
            const double h01 = -2.0 * th3 + 3.0 * th2, h11 = th3 - th2;
            for (int i = 0; i < W; ++i)
                xs[i] = h00 * xa[i] + h10 * hh * fa[i] + h01 * xb[i] + h11 * hh * fb[i];
        }}
        fjr_eval(c, tk, xk, piece, xdot, tau); ++evals;
        double* row = lg + *logged * LOGW;
        for (int i = 0; i < NX; ++i) row[i] = xk[i];
        for (int j = 0; j < NQ; ++j) row[NX + j] = tau[j];
        ++*logged; ++*next;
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

/* Advance n arms until their integration covers t1 (or reaches t_end), and write the
   log samples k lp in [t0, t1) (m per arm; NaN where none). A step ends exactly at each
   disturbance edge and at t_end, never at t1: the steps do not depend on the update
   period. Returns the number of derivative evaluations. */
long {name}(long n, double t0, double t1, const double* restrict opt,
            const double* restrict traj, long nb, const double* restrict breaks,
            const double* restrict ext, const double* restrict par, double* restrict state,
            long m, double* restrict log) {{
    const double rtol = opt[0], atol = opt[1], hmax = opt[2], bound = opt[3], lp = opt[4];
    const double t_end = opt[6];
    long total = 0;
    for (long a = 0; a < n; ++a) {{
        fjr_ctx c = {{traj, par + a * NPAR, breaks, ext, nb}};
        double* s = state + a * STATE_SIZE;
        double* lg = log + a * m * LOGW;
        for (long j = 0; j < m * LOGW; ++j) lg[j] = NAN;
        if (s[S_FAIL] >= 0.0) continue;
        double* x = s + S_X;
        double* f = s + S_F;
        long evals = 0, logged = 0, next = (long)ceil(t0 / lp - 1e-9);
        long piece;
        if (s[S_PIECE] < 0.0) {{  /* the start: the derivative at t = S_T */
            piece = fjr_piece(&c, s[S_T]);
            fjr_eval(&c, s[S_T], x, piece, f, 0); ++evals;
            s[S_PIECE] = piece;
            for (int i = 0; i < W; ++i) {{ s[S_XP + i] = x[i]; s[S_FP + i] = f[i]; }}
        }}
        /* the samples of the last step that reach into [t0, t1) */
        evals += fjr_emit(&c, lg, m, &logged, &next, lp, t0, t1, s[S_TP], s + S_XP, s + S_FP,
                          s[S_T], x, f, (long)s[S_PIECE], s[S_TP] >= s[S_T]);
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
            evals += fjr_emit(&c, lg, m, &logged, &next, lp, t0, t1, t, s + S_XP, s + S_FP,
                              tn, x, f, piece, 0);
            if (fjr_bad(x, bound)) {{ s[S_FAIL] = tn; break; }}
            /* the next step size; a step shortened to reach `stop` keeps the longer one */
            double g = norm > 0.0 ? 0.9 * pow(norm, {exponent}) : 5.0;
            g = g > 5.0 ? 5.0 : g;
            if (!clipped || hh * g > s[S_H]) s[S_H] = hh * g;
        }}
        s[S_EVALS] += evals;
        total += evals;
    }}
    return total;
}}

/* the reference (5 NQ) at n times, as the compiled loop sees it */
void {name}_reference(long n, const double* restrict traj, const double* restrict t,
                      double* restrict out) {{
    for (long i = 0; i < n; ++i) fjr_reference(traj, t[i], out + NREF * i);
}}

/* tau of n arms at the time their integration reached (the run's last sample) */
void {name}_tau(long n, const double* restrict traj, long nb, const double* restrict breaks,
                const double* restrict ext, const double* restrict par,
                const double* restrict state, double* restrict out) {{
    for (long a = 0; a < n; ++a) {{
        fjr_ctx c = {{traj, par + a * NPAR, breaks, ext, nb}};
        const double* s = state + a * STATE_SIZE;
        double xdot[W];
        fjr_eval(&c, s[S_T], s + S_X, fjr_piece(&c, s[S_T]), xdot, out + NQ * a);
    }}
}}
"""


def state_size(width: int) -> int:
    """Entries of one arm's integrator state (the driver's STATE_SIZE)."""
    return 8 + 4 * width


#: Offsets in an arm's integrator state (the driver's S_* for the ones Python reads).
S_T, S_X = 0, 1


def s_index(width: int) -> dict[str, int]:
    """Offsets of the driver's scalar state entries for a loop state of `width`."""
    w = width
    return {"h": 2 + 4 * w, "piece": 3 + 4 * w, "fail": 4 + 4 * w, "steps": 5 + 4 * w,
            "rejects": 6 + 4 * w, "evals": 7 + 4 * w}  # fmt: skip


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


class Stepper:
    """The compiled stepper of one controller: `advance` and `tau` on caller-owned arrays."""

    def __init__(self, lib_path, width: int, name: str, joints: int = 2) -> None:
        self.path = lib_path
        self.width = width  # w: entries of the loop's state per arm
        self.joints = joints  # q: the arm's joints
        self.state_size = state_size(width)
        self.index = s_index(width)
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
        state[:, 2 + 2 * w : 2 + 3 * w] = x0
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
        if state.shape != (n, self.state_size) or log.ndim != 3 or log.shape[0] != n:
            raise ValueError("state must be (n, state_size) and log (n, m, 10)")
        width = ext_width(self.joints)
        if breaks.shape != (ext.shape[0],) or ext.shape[1:] != (width,):
            raise ValueError(f"breaks (nb,) and ext (nb, {width}): one row per piece")
        p = [a.ctypes.data_as(self._dp) for a in arrays]
        nb, m, fn = ext.shape[0], log.shape[1], self._advance

        def advance(t0: float, t1: float) -> int:
            return fn(n, t0, t1, p[0], p[1], nb, p[2], p[3], p[4], p[5], m, p[6])

        advance.keepalive = arrays
        return advance

    def reference(self, traj, times) -> np.ndarray:
        """(10, T): the reference at `times`, from the same compiled code as the loop's."""
        traj = np.ascontiguousarray(traj, float)
        times = np.ascontiguousarray(times, float)
        out = np.zeros((times.size, reference_size(self.joints)))
        dp = self._dp
        self._reference(
            times.size, traj.ctypes.data_as(dp), times.ctypes.data_as(dp), out.ctypes.data_as(dp)
        )
        return out.T

    def tau(self, traj, breaks, ext, params, state) -> np.ndarray:
        """(n, 2): each arm's torque at the time its integration reached."""
        n = params.shape[0]
        out = np.zeros((n, self.joints))
        arrays = [np.ascontiguousarray(a, float) for a in (traj, breaks, ext, params, state)]
        p = [a.ctypes.data_as(self._dp) for a in arrays]
        self._tau(n, p[0], ext.shape[0], p[1], p[2], p[3], p[4], out.ctypes.data_as(self._dp))
        return out


_CACHE: dict[str, Stepper] = {}


def stepper_function(
    controller: str, nominal: ArmParams, constants, gain: HinfGain | None, method: str = "bs3"
) -> Stepper:
    """The compiled stepper of the closed loop `functions.loop_tape(...)` under the
    Runge-Kutta pair `method` (`TABLEAUX`), cached."""
    if method not in TABLEAUX:
        raise ValueError(f"method must be one of {tuple(TABLEAUX)}, got {method!r}")
    # repr of the (dataclass) inputs: the in-process key, cheaper than `cache_key`'s JSON
    arm = nominal.key() if hasattr(nominal, "key") else nominal
    key = repr((controller, arm, constants, method))
    if gain is not None:
        key += gain.P.tobytes().hex() + gain.dtd_inv.tobytes().hex()
    if key in _CACHE:
        return _CACHE[key]
    tape, outputs = loop_tape(controller, nominal, constants, gain)
    q = n_joints(nominal)
    width = 4 * q + controller_state_size(controller, q)
    body = "\n    ".join(tape.lines + [f"out[{k}] = {_c(y)};" for k, y in enumerate(outputs)])
    name = "fjr_stepper"
    src = (
        "#include <math.h>\n"
        "static void fjr_loop_eval(const double* restrict in, double* restrict out) {\n"
        f"    {body}\n}}\n"
        + reference_source(q)
        + _DRIVER.format(
            w=width,
            nq=q,
            n_in=tape.n_inputs,
            n_out=len(outputs),
            n_ref=reference_size(q),
            n_par=tape.n_inputs - width - reference_size(q) - 2 * q,
            n_ext=2 * q,
            log_w=log_width(q),
            ext_w=ext_width(q),
            name=name,
            **_stages_source(method),
        )
    )
    _CACHE[key] = Stepper(build_library(src, name), width, name, q)
    return _CACHE[key]
