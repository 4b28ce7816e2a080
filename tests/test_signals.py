"""The samples' fast constructor (hhbus_common.signals.fast_init, issue 15) is the dataclass's own:
the same signature, defaults, values and errors, and the frozen dataclass's guarantees (equality,
hashing, replace, pickling, no assignment) kept."""
from __future__ import annotations

import dataclasses
import inspect
import pickle
import random

import pytest

from hhbus_common.signals import (CycleReferenceSample, DriverCommandSample, HstCommandSample, PlantStateSample,
                                  check_fields, fast_init, from_fields)

SAMPLES = (CycleReferenceSample, DriverCommandSample, HstCommandSample, PlantStateSample)


def _stock(cls):
    """The same fields as `cls` in a frozen dataclass with the __init__ dataclasses generates."""
    spec = [(f.name, f.type, dataclasses.field(default=f.default)) if f.default is not dataclasses.MISSING
            else (f.name, f.type) for f in dataclasses.fields(cls)]
    return dataclasses.make_dataclass(cls.__name__, spec, frozen=True)


def _values(cls, rng: random.Random, with_defaults: bool) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING and not with_defaults:
            continue
        kind = f.type if isinstance(f.type, str) else f.type.__name__
        out[f.name] = {"int": rng.randrange(-5, 10**6), "bool": rng.random() < 0.5}.get(kind, rng.uniform(-1e6, 1e6))
    return out


def _fields(sample) -> tuple:
    return tuple(getattr(sample, f.name) for f in dataclasses.fields(sample))


def _same(a: tuple, b: tuple) -> bool:
    """Equal element by element, of the same types, NaN equal to NaN (tuples compared recursively)."""
    def one(x, y):
        if isinstance(x, tuple):
            return isinstance(y, tuple) and _same(x, y)
        return type(x) is type(y) and (x == y or (x != x and y != y))
    return len(a) == len(b) and all(one(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("cls", SAMPLES, ids=lambda c: c.__name__)
def test_fast_init_builds_what_the_dataclass_init_builds(cls):
    stock = _stock(cls)
    assert cls.__init__ is not stock.__init__
    signature = [(p.name, p.kind, p.default) for p in inspect.signature(cls).parameters.values()]
    stock_signature = [(p.name, p.kind, p.default) for p in inspect.signature(stock).parameters.values()]
    assert _same(tuple(signature), tuple(stock_signature))
    rng = random.Random(15)
    for with_defaults in (False, True):
        for _ in range(20):
            values = _values(cls, rng, with_defaults)
            sample = cls(**values)
            assert _same(_fields(sample), _fields(stock(**values)))
            assert _same(_fields(cls(*_fields(sample))), _fields(sample))  # positional
            assert list(vars(sample)) == [f.name for f in dataclasses.fields(cls)]  # nothing else stored
    required = [f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING]
    values = _values(cls, rng, False)
    with pytest.raises(TypeError, match=required[-1]):
        cls(**{k: v for k, v in values.items() if k != required[-1]})
    with pytest.raises(TypeError, match="not_a_field"):
        cls(**values, not_a_field=1.0)
    with pytest.raises(TypeError):
        cls(*_fields(cls(**values)), 0.0)  # one positional too many


@pytest.mark.parametrize("cls", SAMPLES, ids=lambda c: c.__name__)
def test_samples_stay_frozen_hashable_replaceable_and_picklable(cls):
    values = _values(cls, random.Random(1), True)
    a, b = cls(**values), cls(**values)
    assert a == b and hash(a) == hash(b) and repr(a) == repr(b)
    first = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(a, first, 1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        delattr(a, first)
    changed = dataclasses.replace(a, step=a.step + 1)
    assert changed != a and changed.step == a.step + 1 and dataclasses.replace(changed, step=a.step) == a
    for protocol in range(2, pickle.HIGHEST_PROTOCOL + 1):
        assert pickle.loads(pickle.dumps(a, protocol)) == a
    assert dataclasses.asdict(a) == values


@pytest.mark.parametrize("cls", SAMPLES, ids=lambda c: c.__name__)
def test_from_fields_builds_what_the_constructor_builds(cls):
    rng = random.Random(3)
    for with_defaults in (False, True):
        values = _values(cls, rng, with_defaults)
        sample, built = from_fields(cls, dict(values)), cls(**values)
        assert type(sample) is cls and _same(_fields(sample), _fields(built))
        assert sample == built and hash(sample) == hash(built) and repr(sample) == repr(built)
        assert set(vars(sample)) == {f.name for f in dataclasses.fields(cls)}
        assert _same(_fields(pickle.loads(pickle.dumps(sample))), _fields(built))  # NaN defaults: not ==
        assert dataclasses.replace(sample, step=7) == dataclasses.replace(built, step=7)
        with pytest.raises(dataclasses.FrozenInstanceError):
            sample.step = 1
        check_fields(cls, sample)
        check_fields(cls, vars(built))
    required = [f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING]
    values = _values(cls, rng, False)
    with pytest.raises(TypeError, match=f"missing fields \\['{required[0]}'\\]"):
        from_fields(cls, {k: v for k, v in values.items() if k != required[0]})
    with pytest.raises(TypeError, match="unknown fields \\['not_a_field'\\]"):
        from_fields(cls, {**values, "not_a_field": 1.0})
    with pytest.raises(TypeError, match="unknown fields \\['not_a_field'\\], missing fields"):
        check_fields(cls, {**{k: v for k, v in values.items() if k != required[0]}, "not_a_field": 1.0})


def test_fast_init_refuses_what_it_cannot_reproduce():
    @dataclasses.dataclass(frozen=True)
    class WithPostInit:
        x: float

        def __post_init__(self):
            pass

    @dataclasses.dataclass(frozen=True)
    class WithFactory:
        x: list = dataclasses.field(default_factory=list)

    for cls in (WithPostInit, WithFactory):
        with pytest.raises(TypeError, match="fast_init"):
            fast_init(cls)
