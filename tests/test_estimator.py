"""fpkit's estimator protocol (fpkit.estimator): scikit-learn's get_params / set_params /
clone / repr conventions, without importing scikit-learn."""

import subprocess
import sys

import numpy as np
import pytest

from fpkit.estimator import Estimator, clone


class Inner(Estimator):
    def __init__(self, k: int = 3, grid=(1, 2)):
        self.k, self.grid = k, grid


class Outer(Estimator):
    def __init__(self, inner: Inner | None = None, *, weight: float = 0.5,
                 level: float = float("nan"), table: dict | None = None):
        self.inner, self.weight, self.level, self.table = inner, weight, level, table


def test_params_are_the_init_arguments_with_nested_names():
    o = Outer(Inner(k=5), weight=0.2)
    assert o.get_params(deep=False) == {"inner": o.inner, "level": o.get_params()["level"],
                                        "table": None, "weight": 0.2}
    deep = o.get_params()
    assert deep["inner__k"] == 5 and deep["inner__grid"] == (1, 2) and deep["inner"] is o.inner


def test_set_params_sets_nested_parameters_and_refuses_unknown_names():
    o = Outer(Inner())
    assert o.set_params(weight=0.9, inner__k=7) is o
    assert o.weight == 0.9 and o.inner.k == 7
    with pytest.raises(ValueError, match=r"invalid parameter 'wieght' for estimator Outer; "
                                         r"valid parameters: \['inner', 'level', 'table', "
                                         r"'weight'\]"):
        o.set_params(wieght=1.0)
    with pytest.raises(ValueError, match="invalid parameter 'weight__x'"):
        o.set_params(weight__x=1)        # weight is not an estimator
    with pytest.raises(ValueError, match="invalid parameter 'nope'"):
        o.set_params(inner__nope=1)


def test_repr_shows_the_parameters_that_differ_from_their_defaults():
    assert repr(Outer()) == "Outer()"         # NaN default equal to itself
    assert repr(Outer(Inner(k=4), weight=0.25)) == "Outer(inner=Inner(k=4), weight=0.25)"


def test_clone_is_unfitted_with_cloned_estimators_and_copied_values():
    table = {"a": [1, 2]}
    o = Outer(Inner(k=2), table=table)
    o.fitted_ = np.ones(3)
    c = clone(o)
    assert type(c) is Outer and not hasattr(c, "fitted_")
    assert c.inner is not o.inner and c.inner.k == 2
    assert c.table == table and c.table is not table and c.table["a"] is not table["a"]


def test_scikit_learn_clones_fpkits_estimators():
    from sklearn.base import clone as sk_clone
    o = Outer(Inner(k=9), weight=0.1)
    c = sk_clone(o)
    assert c is not o and c.get_params()["inner__k"] == 9 and c.weight == 0.1


def test_init_with_star_args_is_refused():
    class Bad(Estimator):
        def __init__(self, *args):
            self.args = args
    with pytest.raises(TypeError, match=r"Bad.__init__ takes \*args"):
        Bad().get_params()


def test_the_localizers_units_import_no_heavy_library_they_do_not_use():
    """What a Dask worker loads to run a localize unit (fpkit.localize.methods.WARM_UP): no
    scikit-learn, no step detection's signal processing, no upload decoder's compiler."""
    code = ("import sys; from fpkit.localize.methods import WARM_UP; import importlib; "
            "[importlib.import_module(m) for m in WARM_UP]; "
            "print(','.join(m for m in ('sklearn', 'scipy.signal', 'scipy.stats', 'numba', "
            "'fpkit.io.decode', 'fpkit.processing.pipeline') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "", f"the localize units' modules imported {out}"
