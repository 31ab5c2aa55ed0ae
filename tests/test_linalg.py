"""The hot-path matrix-vector products of sbcontrol_core.linalg."""
import numpy as np

from sbcontrol_core.linalg import RowBands, matvec, row_bands


def test_row_bands_equal_the_dense_product():
    """Rows zero outside one column range each (an empty row, a full row, single entries):
    the banded product equals A @ x to rounding, and row_bands keeps a matrix dense when
    its bands would not save work."""
    rng = np.random.default_rng(1)
    n, m = 40, 300
    A = np.zeros((n, m))
    for i in range(n):
        lo = rng.integers(0, m - 10)
        A[i, lo:lo + rng.integers(1, 10)] = rng.normal(size=1)
    A[3] = 0.0                                   # an empty row
    A[7] = rng.normal(size=m)                    # a full row
    x = rng.normal(size=m)
    B = RowBands(A)
    assert B.lo[3] == B.hi[3] == 0 and (B.lo[7], B.hi[7]) == (0, m)
    assert np.max(np.abs(matvec(B, x) - A @ x)) <= 1e-13 * np.abs(A).sum(axis=1).max()
    assert isinstance(row_bands(A), RowBands)
    dense = rng.normal(size=(n, m))
    assert not isinstance(row_bands(dense), RowBands)


def test_plant_samples_use_the_bands():
    """The hyperbolic plant's sample matrix (cell averages of the characteristic nodes) is
    banded: a few nodes per sample, so outputs(M) costs O(M), not O(M x nodes)."""
    from sbcontrol_core.examples import get_example, resolve_parameters
    ex = get_example("automatica2023-regulation")
    plant = ex.make_plant(resolve_parameters(ex))
    S = plant._sample_matrix(400)
    assert isinstance(S, RowBands) and S.fill < 0.01
    x = plant.outputs(400)["x"].ravel()
    assert np.max(np.abs(x - S.A @ plant.X)) <= 1e-14 * max(1.0, np.abs(x).max())
