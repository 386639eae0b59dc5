"""The parameter protocol of fpkit's estimators: scikit-learn's conventions, without importing
scikit-learn.

An estimator's parameters are its ``__init__``'s keyword arguments, stored unchanged as
attributes of the same names; what :meth:`fit` learns ends in ``_``. :class:`Estimator` gives
``get_params`` / ``set_params`` (nested ``outer__inner`` names, as scikit-learn's) and a
``repr`` of the parameters that differ from their defaults; :func:`clone` makes an unfitted
copy with the same parameters. ``sklearn.base.clone`` and scikit-learn's meta-estimators work
on these classes as on their own.

Importing ``sklearn.base`` costs about a second (it loads ``scipy.stats`` and more), paid by
every process that unpickles a localizer's unit, each Dask worker included; the localizers need
only this protocol from it.
"""

from __future__ import annotations

import copy
import inspect
import math
from typing import Any, TypeVar

E = TypeVar("E", bound="Estimator")


def _is_nan(v: Any) -> bool:
    return isinstance(v, float) and math.isnan(v)


class Estimator:
    """Base of an estimator whose ``__init__`` takes its parameters by name (no ``*args``)
    and stores each unchanged as the attribute of the same name."""

    @classmethod
    def _param_names(cls) -> list[str]:
        init = cls.__init__
        if init is object.__init__:
            return []
        params = inspect.signature(init).parameters.values()
        if any(p.kind == p.VAR_POSITIONAL for p in params):
            raise TypeError(f"{cls.__name__}.__init__ takes *args: an estimator's parameters "
                            "are named")
        return sorted(p.name for p in params if p.name != "self" and p.kind != p.VAR_KEYWORD)

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The parameters, ``{name: value}``; ``deep``: with those of parameters that are
        estimators themselves, as ``name__inner``."""
        out: dict[str, Any] = {}
        for name in self._param_names():
            v = getattr(self, name)
            if deep and hasattr(v, "get_params") and not isinstance(v, type):
                out.update((f"{name}__{k}", x) for k, x in v.get_params().items())
            out[name] = v
        return out

    def set_params(self: E, **params) -> E:
        """Set parameters by name (``name__inner`` sets a parameter of the estimator in
        ``name``); returns the estimator.

        Raises
        ------
        ValueError
            A name that is not a parameter (the message lists the valid ones).
        """
        valid = self.get_params(deep=True)
        nested: dict[str, dict[str, Any]] = {}
        for key, value in params.items():
            name, sep, inner = key.partition("__")
            if name not in valid or (sep and not hasattr(valid[name], "set_params")):
                raise ValueError(f"invalid parameter {key!r} for estimator "
                                 f"{type(self).__name__}; valid parameters: "
                                 f"{sorted(self._param_names())}")
            if sep:
                nested.setdefault(name, {})[inner] = value
            else:
                setattr(self, name, value)
                valid[name] = value
        for name, sub in nested.items():
            valid[name].set_params(**sub)
        return self

    def __repr__(self) -> str:
        """``Name(param=value, ...)`` of the parameters whose repr differs from their
        default's (scikit-learn's "changed only" form)."""
        sig = inspect.signature(type(self).__init__).parameters
        shown = []
        for name in self._param_names():
            v, default = getattr(self, name), sig[name].default
            if default is inspect.Parameter.empty or (
                    repr(v) != repr(default) and not (_is_nan(v) and _is_nan(default))):
                shown.append(f"{name}={v!r}")
        return f"{type(self).__name__}({', '.join(shown)})"


def clone(estimator: E) -> E:
    """A new, unfitted estimator with ``estimator``'s parameters: parameters that are
    estimators are cloned, others deep-copied (as ``sklearn.base.clone``)."""
    params = {}
    for name, v in estimator.get_params(deep=False).items():
        params[name] = clone(v) if hasattr(v, "get_params") and not isinstance(v, type) \
            else copy.deepcopy(v)
    return type(estimator)(**params)
