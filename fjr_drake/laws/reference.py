"""The reference the laws read: q_d and its time derivatives 1 to 4, as one 10-vector.

Backstepping differentiates the desired trajectory four times (Theorem 1:
u_f2 needs d/dt u_f1, and tau needs d/dt u_f2), so every law takes
ref = (q_d, dq_d, ddq_d, d3q_d, d4q_d), two entries per derivative, the
layout a Drake `TrajectorySource(output_derivative_order=4)` writes.
"""

from __future__ import annotations

import numpy as np

__all__ = ["REFERENCE_DERIVATIVES", "REFERENCE_SIZE", "reference_size", "split_reference"]

#: Number of time derivatives of q_d the laws need.
REFERENCE_DERIVATIVES = 4
#: Entries of the reference vector of the paper's arm: q_d and its 4 derivatives, 2 joints
#: each (an n-joint arm's: `reference_size(n)`).
REFERENCE_SIZE = 2 * (REFERENCE_DERIVATIVES + 1)


def reference_size(n: int) -> int:
    """Entries of the reference vector of an n-joint arm: 5 n."""
    return n * (REFERENCE_DERIVATIVES + 1)


def split_reference(ref) -> list:
    """[q_d, dq_d, ddq_d, d3q_d, d4q_d] (n-vectors, or (n, N) batches) of the 5n-vector."""
    ref = np.asarray(ref)
    n = ref.shape[0] // (REFERENCE_DERIVATIVES + 1)
    return [ref[n * k : n * k + n] for k in range(REFERENCE_DERIVATIVES + 1)]
