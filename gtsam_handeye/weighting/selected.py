"""The covariance blocks the re-estimation needs, from a sparse factorisation (a selected inverse).

The variance components' re-estimation (:class:`~gtsam_handeye.weighting.reml.RemlSums`) needs, per
station (row block), the covariance ``C = N^-1`` of the coordinates that station sees, never all of C. A
drift model has many coordinates (a robot-world pose per station) but a simple pattern:

* g *global* columns that many stations see (hand-eye, scale, clock offset: at most a few dozen);
* n *local* blocks of 6 columns (a pose each), every station seeing at most two neighbouring ones (a
  station its own robot-world pose, a drift link the poses of its two stations): a chain.

The information is then ``N = [[T, F], [F^T, A]]`` with T block tridiagonal (diagonal blocks D_i, blocks
B_i between local blocks i and i + 1), F (6n, g) and A (g, g). Odd-even (cyclic) reduction eliminates
every other local block at once: a sparse block Cholesky factorisation in the nested-dissection order of
the chain, log2(n) batched numpy steps of O(n (6 + g)^3) work in all. Running the levels back gives the
blocks of C on the pattern of N (Takahashi's equations): the diagonal blocks, those of neighbouring local
blocks, the local-global and the global-global ones, which are all the stations need, and the log
determinant of N on the way. Neither N nor C is ever formed densely.

:class:`ChainLayout` maps each station's columns (its *support*, (m,) indices into the p coordinates) to
those blocks: the stations' (m, m) information blocks are summed into N by one ``bincount``, and each
station's (m, m) block of C is gathered by one fancy index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Local blocks are poses: 6 columns each.
BLOCK = 6
#: At most this many row blocks (stations, links, other factors) see one local block; a key seen by more
#: is global (a chain's pose: its station and its two links).
LOCAL_MAX_ROWS = 3
#: The largest number of global columns for which the layout is used (the work grows with its cube).
MAX_GLOBAL = 48


@dataclass(frozen=True)
class ChainLayout:
    """Where each station's columns sit in the packed blocks of a chain-structured information matrix.

    Packed arrays (information and covariance alike) concatenate the local diagonal blocks (n, 6, 6), the
    neighbour blocks (n - 1, 6, 6) ``[i, i + 1]``, the local-global blocks (n, 6, g), the global block
    (g, g) and one spare entry (the sink of the entries that are not stored: zero in a covariance).

    Attributes:
        n_local: n, the local blocks.
        n_global: g, the global columns.
        scatter: (N, m, m) the packed index of each station's information entry (the sink for the entries
            of a block's lower triangle, which its upper one carries, and for the padding).
        gather: (N, m, m) the packed index of each station's covariance entry (the zero for the padding).
        block: (p + 1,) each column's local block (-1: global, -2: the padding column p).
        offset: (p + 1,) each column's offset in its block, or its index among the global columns.
    """

    n_local: int
    n_global: int
    scatter: np.ndarray
    gather: np.ndarray
    block: np.ndarray
    offset: np.ndarray

    @property
    def size(self) -> int:
        """Entries of a packed array."""
        n, g, b = self.n_local, self.n_global, BLOCK
        return n * b * b + max(n - 1, 0) * b * b + n * b * g + g * g + 1

    @classmethod
    def detect(cls, support: np.ndarray, dims: np.ndarray, pad: int) -> ChainLayout | None:
        """The layout of stations with ``support`` over keys of ``dims``, or None when it is no chain.

        Args:
            support: (N, m) each station's columns (indices into the p coordinates; ``pad`` for padding).
            dims: (number of keys,) the tangent dimension of each key, in column order (6 per pose, 1 per
                float): key j holds the columns ``sum(dims[:j]) ...``.
            pad: the padding column (p).

        Returns:
            The layout, or None: no local block, more than :data:`MAX_GLOBAL` global columns, or a
            station that sees two local blocks that are not neighbours in key order.
        """
        dims = np.asarray(dims, dtype=np.int64)
        starts = np.concatenate(([0], np.cumsum(dims)))
        key_of = np.append(np.repeat(np.arange(len(dims)), dims), -1)  # the padding column: key -1
        keys = key_of[support]  # (N, m)
        rows = np.repeat(np.arange(len(support)), support.shape[1])
        pairs = np.unique(rows * (len(dims) + 1) + keys.ravel() + 1)
        seen = np.bincount(pairs % (len(dims) + 1), minlength=len(dims) + 1)[1:]  # row blocks per key
        local = (dims == BLOCK) & (seen <= LOCAL_MAX_ROWS)
        n_local = int(local.sum())
        n_global = int(dims[~local].sum())
        if n_local == 0 or n_global > MAX_GLOBAL:
            return None
        # Each column: its local block (-1: global) and offset, or its global index.
        block_of_key = np.where(local, np.cumsum(local) - 1, -1)
        global_start = np.concatenate(([0], np.cumsum(np.where(local, 0, dims))))
        columns = np.arange(starts[-1])
        key = key_of[:-1]
        offset = columns - starts[key]
        block = np.append(block_of_key[key], -2)  # -2: padding
        where = np.append(np.where(local[key], offset, global_start[key] + offset), 0)
        b_s, o_s = block[support], where[support]
        stations_blocks = np.where(b_s >= 0, b_s, -1)
        lo = np.where(b_s >= 0, b_s, np.iinfo(np.int64).max).min(axis=1)
        hi = stations_blocks.max(axis=1)
        if np.any((hi >= 0) & (hi - lo > 1)):
            return None
        layout = cls(n_local, n_global, np.empty(0, np.int64), np.empty(0, np.int64), block, where)
        scatter, gather = layout._indices(b_s[:, :, None], o_s[:, :, None], b_s[:, None, :], o_s[:, None, :])
        return cls(n_local, n_global, scatter, gather, block, where)

    def pack_block(self, columns: np.ndarray) -> np.ndarray | None:
        """The packed indices (m, m) of one more factor's information on ``columns`` (m,), or None when it
        couples local blocks that are not neighbours (outside the chain's pattern)."""
        b, o = self.block[columns], self.offset[columns]
        local = b[b >= 0]
        if len(local) and local.max() - local.min() > 1:
            return None
        return self._indices(b[:, None], o[:, None], b[None, :], o[None, :])[0]

    def _offsets(self) -> tuple[int, int, int, int]:
        n, g, b = self.n_local, self.n_global, BLOCK
        o_off = n * b * b
        f_off = o_off + max(n - 1, 0) * b * b
        a_off = f_off + n * b * g
        return o_off, f_off, a_off, a_off + g * g

    def _indices(self, ba: np.ndarray, oa: np.ndarray, bc: np.ndarray, oc: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Packed (scatter, gather) indices of the entries (a, c) with blocks ``ba``, ``bc`` (-1 global, -2
        padding) and offsets ``oa``, ``oc`` (within the block, or the global index)."""
        g, b = self.n_global, BLOCK
        o_off, f_off, a_off, sink = self._offsets()
        ba, bc, oa, oc = np.broadcast_arrays(ba, bc, oa, oc)
        scatter = np.full(ba.shape, sink, dtype=np.int64)
        gather = np.full(ba.shape, sink, dtype=np.int64)
        lla, llc = ba >= 0, bc >= 0
        same = lla & llc & (ba == bc)
        scatter[same] = gather[same] = (ba * b * b + oa * b + oc)[same]
        up = lla & llc & (bc == ba + 1)  # [i, i + 1]
        scatter[up] = gather[up] = (o_off + ba * b * b + oa * b + oc)[up]
        down = lla & llc & (ba == bc + 1)  # [i + 1, i]: the transpose of the stored [i, i + 1]
        gather[down] = (o_off + bc * b * b + oc * b + oa)[down]
        lg = lla & (bc == -1)
        scatter[lg] = gather[lg] = (f_off + ba * b * g + oa * g + oc)[lg]
        gl = (ba == -1) & llc
        gather[gl] = (f_off + bc * b * g + oc * g + oa)[gl]
        gg = (ba == -1) & (bc == -1)
        scatter[gg] = gather[gg] = (a_off + oa * g + oc)[gg]
        return scatter, gather

    def pack(self, blocks: np.ndarray) -> np.ndarray:
        """The packed information: the stations' (N, m, m) blocks summed at :attr:`scatter`."""
        return np.bincount(self.scatter.ravel(), weights=blocks.ravel(), minlength=self.size)

    def unpack(self, packed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Views ``(D (n, 6, 6), B (n - 1, 6, 6), F (n, 6, g), A (g, g))`` of a packed array."""
        n, g, b = self.n_local, self.n_global, BLOCK
        o_off, f_off, a_off, sink = self._offsets()
        return (packed[:o_off].reshape(n, b, b), packed[o_off:f_off].reshape(max(n - 1, 0), b, b),
                packed[f_off:a_off].reshape(n, b, g), packed[a_off:sink].reshape(g, g))

    def selected_inverse(self, packed: np.ndarray) -> tuple[np.ndarray, float]:
        """The blocks of ``C = N^-1`` on the pattern of N, packed, and ``log det N``.

        Raises:
            numpy.linalg.LinAlgError: N is not positive definite (a direction the data do not determine).
        """
        out, _, logdet = self.solve(packed, None)
        return out, logdet

    def solve(self, packed: np.ndarray, rhs: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None, float]:
        """:meth:`selected_inverse` of the packed N and the solution x (p,) of ``N x = rhs`` (rhs (p,) in the
        coordinates' order; None: no solve).

        Raises:
            numpy.linalg.LinAlgError: N is not positive definite.
        """
        D, B, F, A = self.unpack(packed)
        n, g = self.n_local, self.n_global
        y, y_g = np.zeros((n, BLOCK, 1 if rhs is not None else 0)), np.zeros((g, 1 if rhs is not None else 0))
        if rhs is not None:
            local = self.block[:-1] >= 0
            y[self.block[:-1][local], self.offset[:-1][local], 0] = rhs[local]
            y_g[self.offset[:-1][~local], 0] = rhs[~local]
        (Sd, So, SF, SA), (x, x_g), logdet = _reduce(D, B, F, A, y, y_g)
        out = np.concatenate((Sd.ravel(), So.ravel(), SF.ravel(), SA.ravel(), [0.0]))
        if rhs is None:
            return out, None, logdet
        sol = np.empty(len(rhs))
        sol[local] = x[self.block[:-1][local], self.offset[:-1][local], 0]
        sol[~local] = x_g[self.offset[:-1][~local], 0]
        return out, sol, logdet

    def covariance_blocks(self, packed_information: np.ndarray, rhs: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray | None, float]:
        """Each station's (m, m) block of ``C = N^-1`` (zero at the padding), ``C rhs`` (or None) and
        ``log det N``."""
        packed, x, logdet = self.solve(packed_information, rhs)
        return packed[self.gather], x, logdet


def _inv_spd(M: np.ndarray) -> tuple[np.ndarray, float]:
    """Inverses of symmetric positive definite (k, q, q) blocks and the sum of their log determinants."""
    L = np.linalg.cholesky(M)
    L_inv = np.linalg.inv(L)
    logdet = 2.0 * float(np.sum(np.log(np.diagonal(L, axis1=-2, axis2=-1))))
    return np.swapaxes(L_inv, -1, -2) @ L_inv, logdet


def _t(M: np.ndarray) -> np.ndarray:
    return np.swapaxes(M, -1, -2)


def _pad(M: np.ndarray, count: int) -> np.ndarray:
    """``M`` (k, ...) with zero blocks appended up to ``count`` blocks."""
    return np.concatenate((M, np.zeros((count - len(M), *M.shape[1:])))) if count > len(M) else M


def _reduce(D: np.ndarray, B: np.ndarray, F: np.ndarray, A: np.ndarray, y: np.ndarray, y_g: np.ndarray
            ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray], float]:
    """Selected inverse of ``N = [[T(D, B), F], [F^T, A]]`` by odd-even reduction of the chain, and a solve.

    Args:
        D, B, F, A: N's blocks (:meth:`ChainLayout.unpack`).
        y, y_g: right-hand sides (n, 6, c) and (g, c) of ``N x = y`` (c may be 0).

    Returns:
        ``((Sd, So, SF, SA), (x, x_g), logdet)``: the diagonal local blocks of C (n, 6, 6), the neighbour
        blocks ``C[i, i + 1]`` (n - 1, 6, 6), the local-global blocks (n, 6, g), the global block (g, g);
        the solution; ``log det N``.
    """
    n, g = len(D), A.shape[0]
    if n <= 1:
        M = np.block([[D[0], F[0]], [F[0].T, A]]) if n else A
        C, logdet = _inv_spd(M[None])
        C = C[0]
        b = D.shape[1] if n else 0
        x = C @ np.concatenate((y.reshape(n * b, -1), y_g))
        return ((C[:b, :b][None][:n], np.zeros((0, *D.shape[1:])), C[:b, b:][None][:n], C[b:, b:]),
                (x[:n * b].reshape(y.shape), x[n * b:]), logdet)
    # Eliminate the odd blocks: each sees its left even neighbour (L = N[o, o - 1]), its right one
    # (R = N[o, o + 1], zero past the end) and the globals (F_o).
    Di, logdet = _inv_spd(D[1::2])
    no, ne = len(Di), (n + 1) // 2
    L = _t(B[0::2][:no])
    R = _pad(B[1::2], no)
    XL, XR, XF, Z = Di @ L, Di @ R, Di @ F[1::2], Di @ y[1::2]
    De = D[0::2] - _pad(_t(L) @ XL, ne)
    De[1:] -= (_t(R) @ XR)[:ne - 1]
    Fe = F[0::2] - _pad(_t(L) @ XF, ne)
    Fe[1:] -= (_t(R) @ XF)[:ne - 1]
    ye = y[0::2] - _pad(_t(L) @ Z, ne)
    ye[1:] -= (_t(R) @ Z)[:ne - 1]
    Ae = A - F[1::2].reshape(-1, g).T @ XF.reshape(-1, g)
    Be = -(_t(L) @ XR)[:ne - 1]
    yg = y_g - F[1::2].reshape(-1, g).T @ Z.reshape(len(Z) * Z.shape[1], -1)
    (Se, Soe, SFe, SA), (xe, x_g), logdet_e = _reduce(De, Be, Fe, Ae, ye, yg)
    # Back: C[o, K] = -X_o C[K, K] over K = (left even, right even, globals); C[o, o] = Di - C[o, K] X_o^T.
    S_l, S_r = Se[:no], _pad(Se[1:], no)
    S_lr = _pad(Soe, no)  # C[left even, right even]
    SF_l, SF_r = SFe[:no], _pad(SFe[1:], no)
    S_ol = -(XL @ S_l + XR @ _t(S_lr) + XF @ _t(SF_l))
    S_or = -(XL @ S_lr + XR @ S_r + XF @ _t(SF_r))
    S_og = -(XL @ SF_l + XR @ SF_r + XF @ SA)
    S_oo = Di - (S_ol @ _t(XL) + S_or @ _t(XR) + S_og @ _t(XF))
    Sd = np.empty_like(D)
    Sd[0::2], Sd[1::2] = Se, 0.5 * (S_oo + _t(S_oo))
    So = np.empty((n - 1, *D.shape[1:]))
    So[0::2] = _t(S_ol)[:len(So[0::2])]
    So[1::2] = S_or[:len(So[1::2])]
    SF = np.empty((n, D.shape[1], g))
    SF[0::2], SF[1::2] = SFe, S_og
    x = np.empty_like(y)
    x[0::2] = xe
    x[1::2] = Z - XL @ xe[:no] - XR @ _pad(xe[1:], no) - XF @ x_g
    return (Sd, So, SF, SA), (x, x_g), logdet + logdet_e
