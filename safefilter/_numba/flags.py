"""numba's compile flags compared without rebuilding their dicts.

numba keys its cache of ``@overload`` implementations by the compile flags in force
(``typing.templates._get_impl``), so every typed call of an overloaded function hashes a
``TargetConfig`` and compares it with the cached keys. Both rebuild the dict of all ~25 options
through their properties each time: 15 of the 100 profiled seconds of the learned family's first
compilation. :func:`faster_flag_keys` gives the same hash and the same equality from a dict of
the defaults and the options actually set; on a numba whose ``TargetConfig`` differs it stands
down (slower, not wrong). docs/architecture.md, "Compiled code and its cache".
"""

from __future__ import annotations

#: Per TargetConfig class: (the options' defaults, the hash numba's __hash__ gives every instance)
_classes: dict = {}

#: The names numba's own methods use: the patch replaces only these bodies.
_EXPECTED = {
    "values": ("options",),
    "__hash__": ("hash", "tuple", "sorted", "values"),
    "__eq__": ("isinstance", "TargetConfig", "values", "NotImplemented"),
}


def _class_facts(cls):
    facts = _classes.get(cls)
    if facts is None:
        defaults = {name: option.default for name, option in cls.options.items()}
        # numba's __hash__ is hash(tuple(sorted(self.values()))): sorted() of a dict is its keys
        facts = _classes[cls] = (defaults, hash(tuple(sorted(defaults))))
    return facts


def _values(self):
    defaults = _class_facts(type(self))[0]
    values = dict(defaults)
    if self._values.keys() <= defaults.keys():
        values.update(self._values)
    else:  # copied from a config of another class: only this class's options count
        values.update((name, value) for name, value in self._values.items() if name in defaults)
    return values


def _hash(self):
    return _class_facts(type(self))[1]


def _equal(self, other):
    from numba.core.targetconfig import TargetConfig

    if not isinstance(other, TargetConfig):
        return NotImplemented
    if type(self) is type(other) and self._values == other._values:
        return True
    return _values(self) == _values(other)


def faster_flag_keys() -> bool:
    """Install the patch (once). Returns whether it is installed."""
    from numba.core import targetconfig

    config = targetconfig.TargetConfig
    if config.values is _values:
        return True
    for name, names in _EXPECTED.items():
        if getattr(config, name).__code__.co_names != names:
            return False
    config.values, config.__hash__, config.__eq__ = _values, _hash, _equal
    return True
