"""The Delta Descriptors authors' sequence operations, re-implemented from their definition for the
parity tests (oravus/DeltaDescriptors, src/ops.py @ 04a226a, performOps "smooth" and "delta"):
column by column with np.convolve(..., "same"), as their loop does. Not vprbench code."""
import numpy as np


def authors_smooth(ft, winL):
    out = ft.astype(np.float64).copy()
    for j in range(ft.shape[1]):
        out[:, j] = np.convolve(ft[:, j], np.ones(winL) / float(winL), "same")
    return out


def authors_delta(ft, winL):
    v = (-1.0 * np.ones(winL)) / (winL / 2.0)
    v[: winL // 2] *= -1
    cols = [np.convolve(ft[:, j], v, "same") for j in range(ft.shape[1])]
    ftC = np.array(cols).transpose()
    return np.array([ft[j] if f.sum() == 0 else f for j, f in enumerate(ftC)])
