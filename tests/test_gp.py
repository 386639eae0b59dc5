"""GP maths against direct dense computations of the thesis's formulas."""

import numpy as np
import pytest

from fpkit import gp


def direct_mi(v, s, d, sf2, ell, sn2):
    """(6.1.1)/beta by the book: entropies of the grid before and after, with inverses."""
    def k(a, b):
        r = np.sqrt(((a[:, None, :] - b[None]) ** 2).sum(-1))
        return sf2 * np.exp(-r / ell)

    def post(a):
        if len(a) == 0:
            return k(v, v)
        return k(v, v) - k(v, a) @ np.linalg.inv(k(a, a) + sn2 * np.eye(len(a))) @ k(a, v)
    return 0.5 * (np.linalg.slogdet(post(d))[1] - np.linalg.slogdet(post(np.vstack([d, s])))[1])


def test_mutual_information_equals_the_dense_formula():
    rng = np.random.default_rng(0)
    v = np.stack(np.meshgrid(np.arange(0, 20, 2.0), np.arange(0, 10, 2.0)), -1).reshape(-1, 2)
    s = rng.uniform(0, 20, (7, 2))
    d = rng.uniform(0, 20, (5, 2))
    got = gp.mutual_information(v, s, variance=50, lengthscale=20, noise=10, given_xy=d)
    assert got == pytest.approx(direct_mi(v, s, d, 50, 20, 10), rel=1e-6)
    assert gp.mutual_information(v, s, variance=50, lengthscale=20, noise=10) == pytest.approx(
        direct_mi(v, s, np.zeros((0, 2)), 50, 20, 10), rel=1e-6)


def test_mutual_information_properties():
    v = np.stack(np.meshgrid(np.arange(0, 10, 2.0), np.arange(0, 10, 2.0)), -1).reshape(-1, 2)
    kw = dict(variance=50, lengthscale=20, noise=10)
    a = np.array([[1.0, 1.0]])
    assert gp.mutual_information(v, np.zeros((0, 2)), **kw) == 0.0
    # information never negative, and less when the spot was already surveyed (submodular)
    fresh = gp.mutual_information(v, a, **kw)
    again = gp.mutual_information(v, a, given_xy=a, **kw)
    assert fresh > again > 0
    # chain rule: I(S1 u S2) = I(S1) + I(S2 | S1)
    b = np.array([[7.0, 3.0]])
    both = gp.mutual_information(v, np.vstack([a, b]), **kw)
    assert both == pytest.approx(fresh + gp.mutual_information(v, b, given_xy=a, **kw))


def test_kernels_and_errors():
    x = np.array([[0.0, 0.0], [3.0, 4.0]])
    for name in gp.KERNELS:
        k = gp.kernel_matrix(x, x, variance=2.0, lengthscale=5.0, kernel=name)
        assert k[0, 0] == pytest.approx(2.0) and 0 < k[0, 1] < 2.0
    assert gp.kernel_matrix(x, x, variance=2.0, lengthscale=5.0)[0, 1] == pytest.approx(
        2 * np.exp(-1))
    with pytest.raises(ValueError, match="unknown kernel 'rbf'; known: exponential"):
        gp.kernel_matrix(x, x, variance=1, lengthscale=1, kernel="rbf")
    c = np.array([[2.0, 0.5], [0.5, 1.0]])
    assert gp.gaussian_entropy(c) == pytest.approx(
        0.5 * np.log(np.linalg.det(c)) + (1 + np.log(2 * np.pi)))


def test_block_cholesky_grows_as_the_dense_factor():
    """Appending blocks gives the factor of the bordered matrix; solves match the dense ones."""
    from scipy.linalg import cholesky, solve_triangular
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 30, (23, 2))
    k = gp.kernel_matrix(x, x, variance=50, lengthscale=20, kernel="exponential") + 10 * np.eye(23)
    f = gp.BlockCholesky()
    for lo, hi in ((0, 5), (5, 6), (6, 17), (17, 23)):
        cross = f.solve(k[:lo, lo:hi]) if lo else np.zeros((0, hi - lo))
        new = cholesky(k[lo:hi, lo:hi] - cross.T @ cross, lower=True)
        f.append(cross, new)
        dense = cholesky(k[:hi, :hi], lower=True)
        np.testing.assert_allclose(f.dense(), dense, atol=1e-10)
        rhs = rng.normal(size=(hi, 3))
        np.testing.assert_allclose(f.solve(rhs), solve_triangular(dense, rhs, lower=True),
                                   atol=1e-10)
    assert f.n == 23


def test_kernel_is_the_functions_settings_and_checks_them():
    k = gp.Kernel(50.0, 20.0, 10.0)
    a, b = np.array([[0.0, 0.0], [3.0, 4.0]]), np.array([[1.0, 1.0]])
    np.testing.assert_array_equal(k.matrix(a, b), gp.kernel_matrix(a, b, variance=50,
                                                                   lengthscale=20))
    v = np.random.default_rng(0).uniform(0, 30, (20, 2))
    assert k.mutual_information(v, a, given_xy=b) == gp.mutual_information(
        v, a, variance=50, lengthscale=20, noise=10, given_xy=b)
    np.testing.assert_array_equal(k.posterior_covariance(v, a), gp.posterior_covariance(
        v, a, variance=50, lengthscale=20, noise=10))
    assert gp.TABLE_6_1 == k and k.replace(noise=4.0).noise == 4.0
    for bad in (dict(variance=0.0), dict(lengthscale=-1.0), dict(noise=-0.1),
                dict(variance=float("nan")), dict(name="cubic")):
        with pytest.raises(ValueError):
            k.replace(**bad)
