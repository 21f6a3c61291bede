"""Rows of several particle arrays packed side by side into one byte buffer, so that one
message per peer carries every field of a migration, a halo or a refresh (no MPI here)."""
from __future__ import annotations

import math

import numpy as np


class RowPacker:
    """The row layout of `templates` (arrays whose first axis is the particle): each row of
    the buffer holds the bytes of one particle's entries of every array, in order."""

    def __init__(self, templates):
        self.layout = [(a.dtype, a.shape[1:], a.dtype.itemsize * math.prod(a.shape[1:]))
                       for a in templates]
        self.row_bytes = sum(w for _, _, w in self.layout)

    def nbytes(self, n_rows):
        return n_rows * self.row_bytes

    def pack(self, arrays, rows, out=None):
        """The rows `rows` of `arrays` as one uint8 buffer (written into `out`'s first bytes
        if given)."""
        k = len(rows)
        size = self.nbytes(k)
        buf = np.empty(size, np.uint8) if out is None else out[:size]
        if k == 0:
            return buf
        view = buf.reshape(k, self.row_bytes)
        offset = 0
        for a, (_, _, width) in zip(arrays, self.layout):
            view[:, offset:offset + width] = np.ascontiguousarray(a[rows]).reshape(k, -1) \
                .view(np.uint8)
            offset += width
        return buf

    def unpack(self, buf, k):
        """The k rows of a packed buffer as one new array per template."""
        view = buf[:self.nbytes(k)].reshape(k, self.row_bytes)
        out, offset = [], 0
        for dtype, shape, width in self.layout:
            out.append(np.ascontiguousarray(view[:, offset:offset + width]).view(dtype)
                       .reshape((k,) + shape))
            offset += width
        return out

    def unpack_into(self, buf, arrays, rows):
        """Write the packed rows into arrays[...][rows]."""
        for a, values in zip(arrays, self.unpack(buf, len(rows))):
            a[rows] = values
