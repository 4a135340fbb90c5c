"""The variance components' fixed point at one point: its sums, the Fisher matrix, the scoring step.

Frames: see docs/frames.md; the model (noise groups, ``Cov_i = sum_k theta_k Q_k,i``) and the re-estimation
rule (iterative MINQUE, the fixed point of restricted maximum likelihood):
:mod:`gtsam_handeye.weighting.variance`. :class:`RemlSums` holds one point's residuals, Jacobians and
component matrices and gives the step's sums ``q_k``, ``tr(P Q_k)`` and the Fisher matrix ``S``, dense for
few coordinates or on each station's own columns for many (a drift model's chain:
:class:`~gtsam_handeye.weighting.selected.ChainLayout`); :func:`scoring_step` takes the step.
"""

from __future__ import annotations

import numpy as np

from gtsam_handeye.weighting.selected import ChainLayout
from gtsam_handeye.weighting.variance import VARIANCE_FLOOR, VECTORISED_INVERSE, inverse_covariances

#: Fisher scoring (its K x K matrix costs K^2 n) is used up to this many components x stations; above,
#: the multiplicative step alone (many stations make the estimate precise in few steps anyway).
FISHER_SCORING_LIMIT = 20_000
#: Above this many estimated coordinates p (e.g. a drift model's robot-world pose per station) the sums use
#: each station's own columns (its keys) only: the information is summed from each station's blocks and
#: the covariance C gathered per station (C itself is one p x p inverse).
SPARSE_COLUMNS = 60
#: Singular values of the Fisher matrix below this share of its largest are dropped by the bounded Newton step
#: (:func:`bounded_step`): collinear components (whose sum alone the data determine) keep their split.
PINV_RCOND = 1e-9


def scoring_step(theta: np.ndarray, q: np.ndarray, trace: np.ndarray, S: np.ndarray | None,
                 quasi: bool = False) -> np.ndarray:
    """One step of the fixed point ``q_k = tr(P Q_k)``: Fisher scoring when it is safe, else multiplicative.

    Fisher scoring (restricted ML's Newton step, ``S theta = q``) converges in a few steps but can
    overshoot when components are nearly collinear (per-axis robot and camera errors); it is taken only
    when every component stays within a factor 10 of its current value. The multiplicative step
    ``theta_k q_k / tr(P Q_k)`` has the same fixed point and always stays positive. ``quasi``: S is an
    approximation of the Fisher matrix (:class:`RemlSums` on each station's columns); the step is then
    ``theta + S^-1 (q - trace)``, whose fixed point is q = trace whatever the approximation.
    """
    newton = None
    if S is not None:
        try:
            newton = theta + np.linalg.solve(S, q - trace) if quasi else np.linalg.solve(S, q)
        except np.linalg.LinAlgError:
            newton = None
    if (newton is not None and np.isfinite(newton).all() and (newton > 0.1 * theta).all()
            and (newton < 10.0 * theta).all()):
        return np.maximum(newton, VARIANCE_FLOOR)
    step = np.where(trace > 0, theta * q / np.maximum(trace, 1e-300), theta)
    return np.maximum(step, VARIANCE_FLOOR)


def inverse_information(N: np.ndarray, symmetrise: bool = True) -> np.ndarray:
    """Inverse of a symmetric information matrix; the pseudo-inverse when it is singular (an undetermined
    direction). ``symmetrise``: return ``(C + C^T) / 2`` (the re-estimation's sums take C as it is)."""
    try:
        out = np.linalg.inv(N)
    except np.linalg.LinAlgError:
        out = np.linalg.pinv(N, hermitian=True)
    return 0.5 * (out + out.T) if symmetrise else out


class RemlSums:
    """The sums of one step of the variance-component fixed point (module docstring) at one point.

    With ``W_i = inv(Cov_i)``, ``C = inv(n_other + sum_i J_i^T W_i J_i)`` and ``P = W - W J C J^T W`` (the
    projected weight, 6N x 6N; only its diagonal blocks ``P_i = W_i - V_i``, ``V_i = U_i C U_i^T``,
    ``U_i = W_i J_i``, are formed):

        q_k = sum_i r_i^T W_i Q_k,i W_i r_i,      trace_k = tr(P Q_k) = sum_i tr(P_i Q_k,i),
        S_kl = tr(P Q_k P Q_l) = sum_i tr((W_i - 2 V_i) Q_k,i W_i Q_l,i) + tr(C A_k C A_l),

    ``A_k = sum_i U_i^T Q_k,i U_i``: the Fisher information of the components is S/2 (restricted ML).
    The residuals, Jacobians and component matrices are fixed at construction (one linearisation point);
    each call takes the covariances of the current components. Work per call: N 6x6 inverses and a few
    batched products over all N stations at once (none per station or per term): O(K N p^2), with S
    O(K^2 N) more.

    Args:
        r: (N, 6) residuals [rad, m].
        J: (N, 6, p) their Jacobians with respect to the p estimated tangent coordinates; with ``support``,
            (N, 6, m) each station's Jacobian on its own m columns.
        Q: (K, N, 6, 6) component matrices (:func:`~gtsam_handeye.weighting.variance.component_matrices`), symmetric.
        support: None, or (N, m) the columns of each station (``p`` for padding, whose Jacobian is zero).
        p: the number of coordinates (needed with ``support``).
        layout: with ``support``: the chain layout of the columns
            (:class:`~gtsam_handeye.weighting.selected.ChainLayout`), or None.

    The sparse form: with ``support`` (or more than :data:`SPARSE_COLUMNS` coordinates of which each
    station sees a few: then found from J), only each station's block of C is used. With a ``layout`` they
    come from the selected inverse of the information summed from the stations' (m, m) blocks (sparse:
    never a p x p matrix); without, from the dense inverse. S's ``tr(C A_k C A_l)`` (O(K p^3) densely) is
    then summed over the pairs of each station with itself (``exact_fisher`` false: the step is the
    quasi-Newton one of :func:`scoring_step`, whose fixed point is unchanged).
    """

    def __init__(self, r: np.ndarray, J: np.ndarray, Q: np.ndarray, support: np.ndarray | None = None,
                 p: int | None = None, layout: ChainLayout | None = None) -> None:
        self.K, self.n = Q.shape[0], Q.shape[1]
        self.p = J.shape[2] if support is None else int(p if p is not None else support.max())
        self.Q = Q
        self.Qf_t = Q.reshape(self.K, self.n * 36).T
        self.support = support
        self.layout = layout if support is not None else None
        if support is None and self.p > SPARSE_COLUMNS:  # each station's columns (padded with the zero column p)
            live = np.any(J != 0.0, axis=1)  # (N, p)
            m = int(live.sum(axis=1).max())
            if 3 * m < self.p:
                order = np.argsort(~live, axis=1, kind="stable")[:, :m]
                self.support = np.where(np.take_along_axis(live, order, axis=1), order, self.p)
                J = np.concatenate((J, np.zeros((self.n, 6, 1))), axis=2)
                J = np.take_along_axis(J, self.support[:, None, :], axis=2)  # (N, 6, m)
        self.width = J.shape[2]
        self.exact_fisher = self.support is None
        self.cols = np.concatenate((J, r[:, :, None]), axis=2)  # [J | r]: W [J | r] = [U | W r]
        self.J_t = self.cols.reshape(self.n * 6, self.width + 1)[:, :self.width].T  # (p, 6N)
        #: log det of the information at the last call's covariances.
        self.logdet = float("nan")
        self._buffers: dict[str, np.ndarray] = {}
        #: The last call's key and sums on few stations without other information (a screen's prediction and
        #: its next iteration ask for the same sums).
        self._last: tuple[tuple[bytes, bool], tuple[np.ndarray, np.ndarray, np.ndarray | None]] | None = None

    def _scatter(self, blocks: np.ndarray) -> np.ndarray:
        """The (p + 1, p + 1) sum of the stations' (n, m, m) blocks at their columns (:attr:`support`)."""
        assert self.support is not None
        size = self.p + 1
        flat = (self.support[:, :, None] * size + self.support[:, None, :]).ravel()
        return np.bincount(flat, weights=blocks.ravel(), minlength=size * size).reshape(size, size)

    def _own_covariance(self, blocks: np.ndarray, n_other: np.ndarray | None, rhs: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray | None]:
        """Each station's (m, m) block of C, and ``C rhs`` (None without ``rhs``), from the stations'
        information blocks (n, m, m) and ``n_other``.

        ``n_other``: None, (p, p) dense, or packed in the :attr:`layout` (its selected inverse is used
        unless ``n_other`` is dense).
        """
        assert self.support is not None
        if self.layout is not None and (n_other is None or n_other.ndim == 1):
            packed = self.layout.pack(blocks)
            if n_other is not None:
                packed += n_other
            try:
                C_own, x, self.logdet = self.layout.covariance_blocks(packed, rhs)
                return C_own, x
            except np.linalg.LinAlgError:  # a direction without information: the pseudo-inverse below
                pass
        p, idx = self.p, self.support
        N = self._scatter(blocks)[:p, :p]
        if n_other is not None and n_other.ndim == 2:
            N = N + n_other
        elif n_other is not None:
            raise ValueError("a packed n_other needs the chain layout")
        C = np.zeros((p + 1, p + 1))  # with the zero row and column of the padding
        C[:p, :p] = inverse_information(N, symmetrise=False)
        sign, logdet = np.linalg.slogdet(N)
        self.logdet = float(logdet) if sign > 0 else -np.inf
        return C[idx[:, :, None], idx[:, None, :]], None if rhs is None else C[:p, :p] @ rhs

    def _work(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A workspace array of ``shape`` for one call's temporaries, reused by the next call (on many stations
        fresh multi-megabyte arrays cost as much in page faults as the products that fill them)."""
        buffer = self._buffers.get(name)
        if buffer is None or buffer.shape != shape:
            buffer = self._buffers[name] = np.empty(shape)
        return buffer

    def _fitted(self, U: np.ndarray, C: np.ndarray) -> np.ndarray:
        """``V_i = U_i C U_i^T`` (n, 6, 6) (C (w, w) shared, or (n, w, w) per station), in the workspace."""
        UC = np.matmul(U, C, out=self._work("UC", U.shape))
        return np.matmul(UC, np.swapaxes(U, -1, -2), out=self._work("V", (self.n, 6, 6)))

    def gradient(self, cov: np.ndarray) -> np.ndarray:
        """``g = sum_i J_i^T W_i r_i`` (p,): the gradient of half the stations' cost at the covariances ``cov``."""
        W = inverse_covariances(cov)
        return self._gradient(W @ self.cols[:, :, :self.width])

    def _gradient(self, U: np.ndarray) -> np.ndarray:
        g = np.swapaxes(U, -1, -2) @ self.cols[:, :, self.width, None]  # (n, w, 1): U_i^T r_i
        if self.support is None:
            return g.sum(axis=0)[:, 0]
        return np.bincount(self.support.ravel(), weights=g.ravel(), minlength=self.p + 1)[:self.p]

    def information_logdet(self, cov: np.ndarray, n_other: np.ndarray | None) -> float:
        """``log det N`` of the information ``n_other + sum_i J_i^T W_i J_i`` at the covariances ``cov``."""
        W = inverse_covariances(cov)
        U = W @ self.cols[:, :, :self.width]
        if self.support is not None:
            self._own_covariance(np.swapaxes(self.cols[:, :, :self.width], -1, -2) @ U, n_other)
            return self.logdet
        sign, logdet = np.linalg.slogdet(self.J_t @ U.reshape(self.n * 6, self.width) + (
            0.0 if n_other is None else n_other))
        return float(logdet) if sign > 0 else -np.inf

    def __call__(self, cov: np.ndarray, n_other: np.ndarray | None, scoring: bool,
                 shift_from: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(q, trace, S)``: (K,), (K,) and (K, K) (None unless ``scoring``) at the covariances ``cov``.

        Args:
            cov: (N, 6, 6) the covariances at the current components
                (:func:`~gtsam_handeye.weighting.variance.covariances`).
            n_other: information about the same coordinates from other factors: None, (p, p), or packed in
                the :attr:`layout` (:meth:`~gtsam_handeye.weighting.selected.ChainLayout.pack`).
            scoring: also form S.
            shift_from: None (q from the residuals as they are), or the :meth:`gradient` ``g_0`` at the
                covariances the point was solved with: q then takes the residuals of the linearised
                re-solve at ``cov``, ``r_i + J_i dx`` with ``dx = -C (g - g_0)`` (the Gauss-Newton step the
                changed weights ask for; zero at a solution with these weights): each step is then the
                restricted-likelihood step of the linearised model, not one at poses held fixed.
        """
        cached = n_other is None and shift_from is None and self.n < VECTORISED_INVERSE
        key = (cov.tobytes(), scoring) if cached else None
        if key is not None and self._last is not None and self._last[0] == key:
            return self._last[1]
        out = self._sums(cov, n_other, scoring, shift_from)
        if key is not None:
            self._last = (key, out)
        return out

    def _sums(self, cov: np.ndarray, n_other: np.ndarray | None, scoring: bool,
              shift_from: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """:meth:`__call__` computed."""
        K, n, Q = self.K, self.n, self.Q
        w = self.width
        W = inverse_covariances(cov)
        WC = np.matmul(W, self.cols, out=self._work("WC", (n, 6, w + 1)))  # [U | W r]
        U = WC[:, :, :w]
        Wr = WC[:, :, w]
        rhs = None if shift_from is None else self._gradient(U) - shift_from
        if self.support is not None:  # N summed from each station's own blocks, C's blocks per station
            C_own, dx = self._own_covariance(np.swapaxes(self.cols[:, :, :w], -1, -2) @ U, n_other, rhs)
            V = self._fitted(U, C_own)
            if dx is not None:  # W (r + J dx) = W r + U dx at each station's columns
                Wr = Wr - (U @ np.append(dx, 0.0)[self.support][:, :, None])[:, :, 0]
        else:
            U_flat = WC.reshape(n * 6, w + 1)[:, :w]
            N = self.J_t @ U_flat
            C = inverse_information(N if n_other is None else n_other + N, symmetrise=False)
            V = self._fitted(U, C)  # (n, 6, 6): the fitted part of W
            if rhs is not None:
                Wr = Wr - U @ (C @ rhs)
        Y = self._work("Y", (2, n, 6, 6))
        np.multiply(Wr[:, :, None], Wr[:, None, :], out=Y[0])
        np.subtract(W, V, out=Y[1])  # P_i = W_i - V_i
        q, trace = Y.reshape(2, n * 36) @ self.Qf_t  # (K,) each: <Q_k, Wr Wr^T>, <Q_k, P> = tr(P Q_k)
        if not scoring:
            return q, trace, None
        if self.support is None:
            return q, trace, fisher_matrix(W, V, Q, U, C, Y[1])
        # sum_i tr((W - 2V) Q_k W Q_l) as in fisher_matrix, tr(C A_k C A_l) over the pairs of a station with itself
        S = (np.subtract(Y[1], V)[None] @ Q).reshape(K, n * 36) @ (Q @ W[None]).reshape(K, n * 36).T
        CB = C_own[None] @ (np.swapaxes(U, -1, -2)[None] @ (Q @ U[None]))  # (K, n, m, m)
        return q, trace, S + CB.reshape(K, -1) @ np.swapaxes(CB, -1, -2).reshape(K, -1).T


def fisher_matrix(W: np.ndarray, V: np.ndarray, Q: np.ndarray, U: np.ndarray, C: np.ndarray,
                  P: np.ndarray | None = None) -> np.ndarray:
    """``S_kl = tr(P Q_k P Q_l)``, the restricted likelihood's information of the components (times 2).

    ``P = W - W J C J^T W``; with ``V_i = U_i C U_i^T`` and ``A_k = sum_i U_i^T Q_k,i U_i``:

        S_kl = sum_i tr((W_i - 2 V_i) Q_k,i W_i Q_l,i) + tr(C A_k C A_l).

    Args:
        W: (n, 6, 6) the weights ``inv(Cov_i)``.
        V: (n, 6, 6) ``U_i C U_i^T``.
        Q: (K, n, 6, 6) the component matrices.
        U: (n, 6, p) ``W_i J_i``.
        C: (p, p) the covariance of the p coordinates (it may include other factors' information).
        P: optional (n, 6, 6) ``W - V`` when the caller has it.

    Returns:
        (K, K).
    """
    K, n, p = Q.shape[0], Q.shape[1], U.shape[2]
    # sum_i tr((W - 2V) Q_k W Q_l) = <(W - 2V) Q_k, (W Q_l)^T> and (W Q_l)^T = Q_l W (both symmetric).
    S = (np.subtract(W - V if P is None else P, V)[None] @ Q).reshape(K, n * 36) @ (Q @ W[None]).reshape(K, n * 36).T
    QU = Q @ U[None]  # (K, n, 6, p)
    CA = C @ (U.reshape(n * 6, p).T @ QU.reshape(K, n * 6, p))  # (K, p, p): C A_k
    return S + CA.reshape(K, -1) @ np.swapaxes(CA, -1, -2).reshape(K, -1).T


def standard_errors(S: np.ndarray) -> np.ndarray:
    """The components' standard errors ``sqrt(2 diag(S^-1))`` from the matrix S of the re-estimation (the
    pseudo-inverse's when S is singular or not positive definite)."""
    try:
        diag = np.diag(np.linalg.inv(S))
        if np.isfinite(diag).all() and (diag > 0).all() and (diag * np.diag(S) < 1e12).all():  # well conditioned
            return np.sqrt(2.0 * diag)
    except np.linalg.LinAlgError:
        pass
    return np.sqrt(np.maximum(2.0 * np.diag(np.linalg.pinv(S, hermitian=True)), 0.0))


def bounded_step(theta: np.ndarray, q: np.ndarray, trace: np.ndarray, S: np.ndarray) -> np.ndarray:
    """The Fisher-scoring step ``theta + d``, ``S d = q - trace`` (the minimum-norm d: S is singular where
    components are collinear, e.g. the robot's translation noise and the camera's along all its axes), with
    every component kept within 0.1-10 times its value: a component the step takes outside is held at the
    bound and the others' step solved with it held (an active set; a component on its way to zero falls
    tenfold per step without stalling the others)."""
    g = q - trace
    lower, upper = 0.1 * theta, 10.0 * theta
    held = np.zeros(len(theta), dtype=bool)
    d = np.zeros(len(theta))
    for _ in range(len(theta)):
        free = ~held
        S_free = S[np.ix_(free, free)]
        rhs = g[free] - S[np.ix_(free, held)] @ d[held]
        d[free] = np.linalg.pinv(S_free, rcond=PINV_RCOND, hermitian=True) @ rhs
        new = theta + d
        out = free & ((new < lower) | (new > upper))
        if not out.any():
            break
        held |= out
        d[out] = np.clip(new[out], lower[out], upper[out]) - theta[out]
    if not np.isfinite(d).all():
        return scoring_step(theta, q, trace, None)
    return np.maximum(np.clip(theta + d, lower, upper), VARIANCE_FLOOR)
