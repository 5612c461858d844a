"""The NMPC's NLP layout: where the stages' states and thrusts and the parameters lie in its vectors.

The NLP (:func:`asvctl.controllers.nmpc._nlp`) and the real-time iteration's linearisation
(:func:`asvctl.controllers.rti._linearisation`) read the same vectors; both take the layout from here.
"""

from __future__ import annotations

from ..model import MODEL_PARAMS
from ..residual import vector_size


def nlp_layout(N: int, nx: int, hidden: int) -> dict:
    """The NLP's decision and parameter vectors as MX symbols, and their parts.

    ``w = [x_0, u_0, ..., x_{N-1}, u_{N-1}, x_N]``; ``p = [ref (6 x (N+1), stage-wise), d (3), dw (3 x N,
    stage-wise), vessel (MODEL_PARAMS, then the residual model's weights), weights (8)]``: stage k's
    disturbance is ``d + dw_k`` (``dw`` the estimator's forecast less its value at stage 0; zeros for a
    constant disturbance). Parts: ``ref`` (6 x (N+1)), ``d``, ``dw`` (3 x N), ``th``, ``wq``, ``X`` and ``U``
    (the stages' states and thrusts, nx x N and 4 x N), ``X_next`` (the states one stage on) and ``x_last``.
    """
    import casadi as ca

    ns = nx + 4
    nth = len(MODEL_PARAMS) + (vector_size(hidden) if hidden else 0)
    W = ca.MX.sym("w", ns * N + nx)
    P = ca.MX.sym("p", 6 * (N + 1) + 3 + 3 * N + nth + 8)
    o = 6 * (N + 1)
    t = o + 3 + 3 * N  # where the vessel's parameters start
    Wm = ca.reshape(W[:ns * N], ns, N)
    return {"w": W, "p": P, "ref": ca.reshape(P[:o], 6, N + 1), "d": P[o:o + 3],
            "dw": ca.reshape(P[o + 3:t], 3, N), "th": P[t:t + nth], "wq": P[t + nth:], "X": Wm[:nx, :],
            "U": Wm[nx:, :], "X_next": ca.horzcat(Wm[:nx, 1:], W[ns * N:]),
            "x_last": W[ns * N:], "nth": nth}
