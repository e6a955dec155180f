"""scikit-learn's estimator protocol without importing scikit-learn at start-up.

Importing anything of scikit-learn costs about 1.4 s (``sklearn.base`` pulls in SciPy's
stats), more than orl's whole start-up budget of ``orl fit`` (0.5 s). ``Params`` gives what
``sklearn.base.BaseEstimator`` gives the estimators: the parameters are the ``__init__``
arguments, stored untouched under their own names; ``get_params`` / ``set_params`` (nested
``a__b`` names too), so that ``sklearn.base.clone``, ``GridSearchCV`` and the rest can drive
them; a repr of the changed parameters; and ``__sklearn_tags__`` (scikit-learn >= 1.6 asks
for it), which imports scikit-learn only when scikit-learn itself calls it.
"""

from __future__ import annotations

import inspect

from orl_cli.errors import OrlError


class Params:
    """Mixin: scikit-learn's parameter protocol, as ``BaseEstimator`` implements it."""

    @classmethod
    def _get_param_names(cls) -> list[str]:
        """The keyword arguments of ``__init__``, sorted (scikit-learn's order)."""
        if cls.__init__ is object.__init__:
            return []
        names = []
        for p in inspect.signature(cls.__init__).parameters.values():
            if p.kind == p.VAR_POSITIONAL:
                raise TypeError(f"{cls.__name__}.__init__ must not take *args (scikit-learn)")
            if p.name != "self" and p.kind != p.VAR_KEYWORD:
                names.append(p.name)
        return sorted(names)

    def get_params(self, deep: bool = True) -> dict:
        """Parameters of this estimator (and, with ``deep``, of estimators among them)."""
        out = {}
        for key in self._get_param_names():
            value = getattr(self, key)
            if deep and hasattr(value, "get_params") and not isinstance(value, type):
                out.update((f"{key}__{k}", v) for k, v in value.get_params().items())
            out[key] = value
        return out

    def set_params(self, **params):
        """Set parameters (``name__sub`` for a parameter of a nested estimator); returns self."""
        valid = self.get_params(deep=True) if params else {}
        nested: dict[str, dict] = {}
        for key, value in params.items():
            name, nest, sub = key.partition("__")
            if name not in valid:
                raise OrlError(
                    f"invalid parameter {name!r} for {type(self).__name__}: "
                    f"use one of {', '.join(self._get_param_names())}"
                )
            if nest:
                nested.setdefault(name, {})[sub] = value
            else:
                setattr(self, name, value)
                valid[name] = value
        for name, sub_params in nested.items():
            valid[name].set_params(**sub_params)
        return self

    def __repr__(self, N_CHAR_MAX: int = 700) -> str:
        """The changed parameters (as scikit-learn's repr shows them), at most N_CHAR_MAX
        characters."""
        defaults = {
            p.name: p.default for p in inspect.signature(type(self).__init__).parameters.values()
        }
        shown = [
            f"{k}={v!r}"
            for k, v in self.get_params(deep=False).items()
            if not _is_default(v, defaults.get(k, inspect.Parameter.empty))
        ]
        text = f"{type(self).__name__}({', '.join(shown)})"
        if len(text) > N_CHAR_MAX:
            half = N_CHAR_MAX // 2
            text = text[:half] + "..." + text[-half:]
        return text

    def __sklearn_tags__(self):
        from sklearn.utils import Tags, TargetTags  # scikit-learn is driving us: it is loaded

        return Tags(estimator_type=None, target_tags=TargetTags(required=False))


def _is_default(value, default) -> bool:
    if value is default:
        return True
    try:
        return type(value) is type(default) and bool(value == default)
    except (TypeError, ValueError):  # arrays and other values without a plain ==
        return False
