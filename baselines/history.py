"""Layout history of an episode: which object layouts a baseline entered, and the moves it made.

A classical baseline moves objects by rules that look only at the current layout, so it can
walk in a circle (clear an obstructor off its target, put it back, clear it again, ...) until
the env's ``max_cycles``. :class:`LayoutHistory` remembers every *layout* (the perceived
objects: colour and position, equal within a tolerance) the episode entered, how many times
it was entered, and the moves (object position -> place point) made from it. The policy
(:class:`baselines.policy.ClassicalPolicy`) asks it, before it commits a move, for the place
points that would take an object back into a layout entered too often or that repeat a move
already made from a revisited layout, and chooses something else.

A step whose actions all failed leaves the layout as it was; that is a *stay*, not a new entry
(retrying a failed pick is bounded separately by ``max_repeats``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["LayoutHistory"]


class LayoutHistory:
    """Object layouts entered during an episode, their entry counts and the moves made.

    Parameters
    ----------
    tol : float
        Two layouts are equal when they hold the same colours and every object of one lies
        within ``tol`` metres of a same-coloured object of the other (objects are at least
        two radii apart, so a small ``tol`` pairs them one-to-one).

    Raises
    ------
    ValueError
        If ``tol`` is not a positive number.
    """

    def __init__(self, tol: float) -> None:
        if not (np.isfinite(tol) and tol > 0):
            raise ValueError(f"tol must be a positive distance (m), got {tol!r}")
        self.tol = float(tol)
        self._pos: list[np.ndarray] = []
        self._col: list[np.ndarray] = []
        self._entries: list[int] = []
        self._moves: list[list[tuple[np.ndarray, np.ndarray]]] = []
        self._last = -1

    def __len__(self) -> int:
        return len(self._pos)

    # ------------------------------------------------------------------ matching
    def _match(self, pos: np.ndarray, col: np.ndarray, k: int) -> np.ndarray | None:
        """Per object of ``pos``, whether it is within ``tol`` of a same-coloured object of
        layout ``k``, and per object of layout ``k`` the same the other way (``None`` when the
        colour counts differ by more than one object)."""
        lp, lc = self._pos[k], self._col[k]
        if abs(len(lp) - len(pos)) > 1:
            return None
        d = np.linalg.norm(pos[:, None, :] - lp[None, :, :], axis=-1)
        d[col[:, None] != lc[None, :]] = np.inf
        return d < self.tol

    def find(self, positions: np.ndarray, colors: np.ndarray) -> int:
        """Index of the recorded layout equal to ``(positions, colors)``, or -1."""
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        col = np.asarray(colors, dtype=np.int64).reshape(-1)
        for k in range(len(self._pos)):
            if len(self._pos[k]) != len(pos):
                continue
            near = self._match(pos, col, k)
            if near is not None and near.any(axis=1).all() and near.any(axis=0).all():
                return k
        return -1

    # ------------------------------------------------------------------ recording
    def enter(self, positions: np.ndarray, colors: np.ndarray) -> int:
        """Record that the episode is at this layout now; returns its index.

        A layout equal to the previous call's is a stay (its entry count is unchanged).
        """
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        col = np.asarray(colors, dtype=np.int64).reshape(-1)
        k = self.find(pos, col)
        if k < 0:
            self._pos.append(pos.copy())
            self._col.append(col.copy())
            self._entries.append(0)
            self._moves.append([])
            k = len(self._pos) - 1
        if k != self._last:
            self._entries[k] += 1
        self._last = k
        return k

    def entries(self, k: int) -> int:
        """How many times layout ``k`` was entered."""
        return self._entries[k]

    def record(self, k: int, moves: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """Remember the moves ``(object position, place point)`` issued from layout ``k``."""
        self._moves[k].extend((np.asarray(a, dtype=np.float64).copy(),
                               np.asarray(b, dtype=np.float64).copy()) for a, b in moves)

    # ------------------------------------------------------------------ queries
    def forbidden_places(self, k: int, positions: np.ndarray, colors: np.ndarray, obj: int,
                         max_entries: int) -> np.ndarray:
        """Place points of object ``obj`` the policy should not use from layout ``k``.

        Two kinds: (1) a place that would turn the layout into one already entered
        ``max_entries`` times (the object back where it was in that layout, everything else
        unchanged); (2) when layout ``k`` is being revisited, the places ``obj`` was moved to
        from ``k`` before (choose another move than last time).

        Parameters
        ----------
        k : int
            Index of the current layout (:meth:`enter`).
        positions, colors : np.ndarray
            The current layout (``(N, 2)`` metres, ``(N,)`` colour classes).
        obj : int
            The object about to move.
        max_entries : int
            Entry cap of a layout.

        Returns
        -------
        np.ndarray
            ``(F, 2)`` points; a place within ``tol`` of one of them is forbidden.
        """
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        col = np.asarray(colors, dtype=np.int64).reshape(-1)
        out: list[np.ndarray] = []
        keep = np.arange(len(pos)) != obj
        rest, rest_c = pos[keep], col[keep]
        for j in range(len(self._pos)):
            if j == k or self._entries[j] < max_entries or len(self._pos[j]) != len(pos):
                continue
            near = self._match(rest, rest_c, j)
            if near is None or not near.any(axis=1).all():
                continue
            extra = np.flatnonzero(~near.any(axis=0))
            if len(extra) == 1 and self._col[j][extra[0]] == col[obj]:
                out.append(self._pos[j][extra[0]])
        if self._entries[k] > 1:
            here = pos[obj]
            out.extend(b for a, b in self._moves[k] if np.hypot(*(a - here)) < self.tol)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    def predicted(self, positions: np.ndarray, colors: np.ndarray,
                  moves: dict[int, np.ndarray]) -> int:
        """Index of the recorded layout the ``moves`` (object -> place point) would lead to,
        or -1 (a new layout)."""
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2).copy()
        for j, p in moves.items():
            pos[int(j)] = np.asarray(p, dtype=np.float64)
        return self.find(pos, colors)
