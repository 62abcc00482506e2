"""A matrix of N×N blocks that moves on by one block without copying: the condensed dynamic MPC's
G, transitions and Hessian follow its shifted nominal in it (``dynamic_qp.CondensedForm``)."""

from __future__ import annotations

import numpy as np


class SlidingWindow:
    """A matrix of N×N blocks that moves on by one block — loses its first block row and column,
    gains a last of each — without copying: it is a view into a buffer of ``CAPACITY`` times its
    size in each direction, whose window advances one block per shift and goes back to the
    buffer's start once it reaches the end (every (CAPACITY − 1)·N shifts). Entries of the buffer
    never written stay zero, so a block triangular matrix keeps its zero blocks when only its lower
    blocks are written; the buffer's pages are touched only as the window reaches them.

    Going back copies the window to the buffer's start (a whole window's copy, the cost shifting
    saves), unless the matrix is ``mirrored``: one whose block rows, once written, never change
    (G, the transitions) has each row that lies in the buffer's last N block rows written to its
    place after the wrap as well, as it is written (``mirror``), so going back is free."""

    CAPACITY = 4  # ≥ 3: the mirrored rows then lie outside every window before the wrap

    def __init__(self, blocks: int, row_block: int, col_block: int, mirrored: bool = False) -> None:
        self.blocks, self.row_block, self.col_block = blocks, row_block, col_block
        self.mirrored = mirrored
        size = self.CAPACITY * blocks
        self.buffer = np.zeros((size * row_block, size * col_block))
        self.end = (self.CAPACITY - 1) * blocks  # the last offset
        self.offset = 0
        self.view = self._view()

    def _view(self) -> np.ndarray:
        o, N = self.offset, self.blocks
        return self.buffer[o * self.row_block : (o + N) * self.row_block, o * self.col_block : (o + N) * self.col_block]

    def mirror(self, first: int = 0) -> None:
        """Copy the window's block rows from ``first`` on, where they lie in the buffer's last N block
        rows, to where the window finds them after the wrap (their blocks from column ``end`` on)."""
        o, N, end, rb, cb = self.offset, self.blocks, self.end, self.row_block, self.col_block
        top = max(o + first, end)
        if top < o + N:
            self.buffer[(top - end) * rb : (o + N - end) * rb, : (o + N - end) * cb] = self.buffer[
                top * rb : (o + N) * rb, end * cb : (o + N) * cb
            ]

    def shift(self) -> None:
        N = self.blocks
        if self.offset == self.end:  # at the end: back to the start (the regions do not overlap)
            if not self.mirrored:
                self.buffer[: N * self.row_block, : N * self.col_block] = self.view
            self.offset = 0
        self.offset += 1
        self.view = self._view()
