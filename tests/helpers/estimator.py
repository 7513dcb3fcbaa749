"""The estimator tests' shared setting: the paper's 8x8 basis on the unit square, a two-bump
density, and the bound-constrained QP oracle (scipy's bounded least squares)."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
from scipy.optimize import lsq_linear

from adacov.runtime.coverage.params import CoverageParams
from adacov.runtime.coverage_config import parse_coverage

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    PAPER = parse_coverage(
        {"region": [[0, 0], [1, 0], [1, 1], [0, 1]], "basis": {"grid": [8, 8], "sigma2": 0.05}}
    )
BASIS = PAPER.basis
M = BASIS.m
ZERO_G = np.zeros((M, 2))


def true_a() -> np.ndarray:
    """A two-bump density on the paper's grid (values 0.1 .. ~6)."""
    d1 = np.sum((BASIS.means - (0.3, 0.3)) ** 2, axis=1)
    d2 = np.sum((BASIS.means - (0.7, 0.8)) ** 2, axis=1)
    return 0.1 + 5 * np.exp(-d1 / 0.02) + 3 * np.exp(-d2 / 0.05)


def with_(**kw: object) -> CoverageParams:
    return dataclasses.replace(PAPER, **kw)


def qp_oracle(S: np.ndarray, c: np.ndarray, beta: float) -> np.ndarray:
    """min 1/2 x^T S x - c^T x, x >= beta, as bounded least squares: |R x - R^-T c|^2 / 2."""
    R = np.linalg.cholesky(S).T
    d = np.linalg.solve(R.T, c)
    return lsq_linear(R, d, bounds=(beta, np.inf), method="bvls", tol=1e-14).x
