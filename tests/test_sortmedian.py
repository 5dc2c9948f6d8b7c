import numpy as np

from tracking.sortmedian import median_rows


def test_median_rows_is_numpys_median():
    rng = np.random.default_rng(3)
    for shape in ((1,), (2,), (7,), (8,), (1, 2), (5, 2), (6, 3)):
        x = rng.normal(size=shape)
        assert np.array_equal(median_rows(x), np.median(x, axis=0))
    x = np.array([[1.0, np.nan], [3.0, 2.0], [2.0, 5.0]])
    assert np.array_equal(median_rows(x), np.median(x, axis=0), equal_nan=True)
