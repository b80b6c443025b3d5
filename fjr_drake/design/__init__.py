"""The H-infinity design of the fictitious control: the vertex LMIs (19) of the paper.

Section II.B (Theorem 2) and section III.B of the paper. The link error
dynamics (16) and the performance output (8) are

    ds/dt = A s + B1 w + B2 u_r,    z = H s + D u_r,    H^T D = 0,  D^T D > 0,
    A = -M^-1 C,    B1 = -M^-1,    B2 = M^-1 K,

and the state-feedback u_r = -(D^T D)^-1 B2^T P s of (10) has L2 gain <= gamma
from w to z if P = P^T > 0 satisfies the HJ inequality (9)

    P A + A^T P + (1/gamma^2) P B1 B1^T P + H^T H - P B2 (D^T D)^-1 B2^T P <= 0.   (9)

With Q = P^-1, (9) multiplied by M Q on the left and by Q M on the right, and
a Schur complement, gives (18); imposed at the vertices i of a box that
contains every state of interest it gives (19):

    [[W_i, M_i Q H^T], [H Q M_i, -I]] <= 0,
    W_i = -C_i Q M_i - M_i Q C_i^T - K_i (D^T D)^-1 K_i + mu I,   mu = 1/gamma^2.  (19)

(docs/paper.md R2: the paper's (17) has C where M belongs; the Schur form (18)
is the consistent one and is what `vertex_matrix` builds.) For fixed mu (19) is
linear in Q; with mu a decision variable it is jointly linear in (Q, mu), so
both selection rules below are semidefinite programs.

Selection rules (docs/paper.md R7: minimising gamma alone drives Q -> 0, i.e.
an unbounded gain):

* ``"max_lambda_min"`` (default): gamma is fixed (given, or ``gamma_factor``
  times the smallest feasible gamma); maximise t subject to Q >= t I. The
  largest lambda_min(Q) is the smallest ||P|| that certifies gamma, hence the
  smallest gain in the sense ||u_r|| <= ||(D^T D)^-1 B2^T|| ||P|| ||s||.
* ``"min_gamma"``: the smallest gamma subject to a certified gain bound
  ||(D^T D)^-1 K M(q2)^-1 P||_2 <= gain_bound for every q2 in the range
  (nominal model, which is what the controller uses). The bound is imposed
  through the linear sufficient condition sym(Q M(c) K^-1 D^T D) >= I/gain_bound
  at the two ends of the cos q2 interval (see `gain_bound_matrix`). The smallest
  gamma lies on the boundary of feasibility, where P is ill-determined, so the
  design then takes gamma = (1 + MIN_GAMMA_SLACK) gamma_opt and picks P by the
  first rule with the gain bound kept.

Strictness. The solver returns points on the boundary of the feasible set, up
to its tolerance (about 1e-9 here). Each vertex matrix is therefore required
to be <= -lmi_margin I, which by the Schur complement gives the transformed (9)
<= -lmi_margin I, a strict inequality, and Q >= q_floor I keeps P = Q^-1
bounded. The result is accepted only after `verify` has checked the returned
(P, Q) independently of the solver; see `verify` for what is checked.

Everything physical comes from `fjr_drake.model.dynamics` (M, C, K) and
`fjr_drake.model.params.ArmParams`; the numbers that are ours (weights, gamma,
bounds) are the constants of `design.spec`, with the reason for each.

Modules: `spec` (DesignSpec and its defaults), `polytope` (the box, its vertices,
the matrices of (19) and (9)), `certificate` (`verify`), `sdp` (the programs in
Drake and cvxpy, `solve_design`), `result` (`LmiDesign`, its JSON, the stored
default design).
"""
