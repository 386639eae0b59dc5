"""The front door: ``import fpkit`` is fast and gives every stage by name; estimators follow
scikit-learn; no plotting function changes matplotlib's global state; one error base."""

import inspect
import subprocess
import sys

import numpy as np
import pytest

import fpkit


def test_import_is_lazy():
    code = ("import sys, fpkit; heavy = [m for m in ('pandas', 'numpy', 'pyarrow', 'matplotlib',"
            " 'sklearn', 'numba', 'scipy') if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "", f"import fpkit imported {out}"


def test_every_public_name_resolves():
    for name in fpkit.__all__:
        assert getattr(fpkit, name) is not None, name
    assert fpkit.GPLocalizer.__module__ == "fpkit.localize.gp_localizer"
    assert fpkit.score is fpkit.scores.score_dataset
    assert callable(fpkit.process) and fpkit.localize.__name__ == "fpkit.localize"
    assert "GPLocalizer" in dir(fpkit) and "GPLocalizer" in (fpkit.__doc__ or "")
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        fpkit.nope  # noqa: B018


def test_every_error_class_has_the_one_base():
    from fpkit import errors
    classes = [c for _, c in inspect.getmembers(errors, inspect.isclass)
               if issubclass(c, Exception)]
    assert len(classes) >= 15
    assert all(issubclass(c, fpkit.FpkitError) for c in classes)
    # every module's error is the errors module's class, not a copy
    from fpkit.io.dataset import DatasetError
    from fpkit.localize.data import LocalizeError
    assert DatasetError is errors.DatasetError and LocalizeError is errors.LocalizeError


@pytest.mark.parametrize("name", ["GPLocalizer", "BlendLocalizer", "WKNNLocalizer",
                                  "FloorClassifier"])
def test_estimators_clone_and_repr(name):
    from sklearn.base import clone
    est = getattr(fpkit, name)()
    params = est.get_params()
    key = next(iter(params))
    c = clone(est)
    assert c is not est and c.get_params() == params
    assert repr(est).startswith(name + "(")
    with pytest.raises(ValueError):
        est.set_params(no_such_parameter=1)
    sig = inspect.signature(type(est).__init__)
    assert set(params) == {p for p in sig.parameters if p != "self"}, key


def test_gp_classes_fit_in_fit():
    from fpkit import gp
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 20, (40, 2))
    y = np.column_stack([np.sin(x[:, 0] / 5), np.cos(x[:, 1] / 4)]) * 10 - 60
    model = gp.IndependentGPs(lengthscale=[5.0, 8.0], noise_ratio=0.1)
    assert not hasattr(model, "variance_")
    model.fit(x, y)
    mu, var = model.predict(x[:5])
    assert mu.shape == (5, 2) and (var > 0).all()
    assert np.abs(mu - y[:5]).max() < 3


def test_plotting_leaves_matplotlib_state_alone():
    import matplotlib
    import matplotlib.pyplot as plt
    import pandas as pd

    from fpkit import plotting
    backend = matplotlib.get_backend()
    before = dict(matplotlib.rcParams)
    lb = pd.DataFrame({"participant_id": ["a", "b"], "total_score": [40.0, 5.0]})
    fig = plotting.scores_figure(lb, 30.0)
    fig2 = plotting.error_cdf_plot({"x": np.array([1.0, 2.0, 3.0])})
    _, ax = plt.subplots()
    fig3 = plotting.scores_figure(lb, 30.0, ax=ax)     # draws into the caller's axes
    assert fig3 is ax.figure and ax.patches
    assert matplotlib.get_backend() == backend
    after = dict(matplotlib.rcParams)
    assert {k for k in before if before[k] != after[k]} == set()
    # the style applied while drawing: the figure's own font size is the library's
    assert fig.axes[0].title.get_fontsize() == plotting.STYLE["axes.titlesize"]
    for f in (fig, fig2, fig3):
        plt.close(f)


def test_no_matplotlib_outside_plotting():
    import re
    from pathlib import Path
    root = Path(fpkit.__file__).parent
    imports = re.compile(r"^\s*(import matplotlib|from matplotlib)", re.M)
    users = sorted(str(p.relative_to(root)) for p in root.rglob("*.py")
                   if imports.search(p.read_text()) and p.name != "plotting.py")
    assert users == [], users
