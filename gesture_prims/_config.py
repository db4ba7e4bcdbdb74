"""Experiment configs: TOML files with a typed schema.

A config has five tables, each a frozen dataclass below; every key is
optional and defaults to the value here. Unknown tables or keys, wrong types
and values outside their choices are `ConfigError`s that name the key and the
file. ``key=value`` overrides (``primitives.k_max=6``, ``dataset.seed=3``) go
through the same checks of each key; the file and all its overrides are merged
first and the values are then checked together, so overrides that are only valid
together (``resampling.n=8 primitives.k_max=6``: the default k_max is 10) are
accepted. A value is read as a TOML value, or as a string when it is not one
(``dataset.source=msrc12``); a list is TOML's, quoted in the shell
(``'primitives.methods=["greedy", "local"]'``), and a value of the wrong type is an
error showing the key's type and the TOML to write.

    [dataset]       source, path, limbs, per_subject, gestures, subjects, reps, seed,
                    rate
    [segmentation]  any field of `SegmentParams` (velocity threshold, ...)
    [resampling]    n, spacing, boundary
    [primitives]    k_max, densities, methods, boundary, weights, threshold,
                    exhaustive_k, n_starts, solver, allow_singular
    [output]        figures, figure_gesture, figure_k
"""

import dataclasses
import math
import tomllib
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ._errors import InputError
from ._exhaustive import MAX_SUBSETS, subset_count
from ._methods import METHODS, SOLVERS
from ._segment import SegmentParams
from ._stats import DENSITIES
from ._validate import BOUNDARIES


class ConfigError(InputError):
    """A config file or override that does not fit the schema."""


@dataclass(frozen=True)
class DatasetConfig:
    """Where the repetitions come from.

    - `source`: ``"simulated"`` (the embedded simulator: `subjects`, `reps`,
      `seed`, `rate`), ``"recordings"`` (a folder of FASTRAK recordings made by
      `gesture-prims record` or `simulate`, with a manifest.csv naming the
      gesture of each), ``"msrc12"`` (a folder of MSRC-12 csv/tagstream files),
      ``"bvh"`` (BVH motion capture: a folder of .bvh files with a manifest.csv, or
      one .bvh file of repetitions; `gesture_prims.bvh_dataset`) or ``"dataset"``
      (a folder saved by `gesture_prims.io.save_dataset`).
    - `path`: the folder (or BVH file) for the non-simulated sources; relative
      paths are relative to the config file.
    - `limbs`: the limb set whose angles the primitives use, from ``"right_arm"``
      (the paper's), ``"left_arm"``, ``"right_leg"``, ``"left_leg"``: `D = 4 x L`
      angles (MSRC-12 and BVH; FASTRAK recordings have one arm). Recordings are
      cut into gestures by the motion of every limb they have.
    - `per_subject`: one gesture per gesture and subject (MSRC-12), named
      ``"G3 Push right/p05"``, instead of one over all subjects.
    - `gestures`: MSRC-12 only, the gesture ids (1..12) to read, e.g. ``[2, 4, 6, 8,
      10, 12]`` for the six iconic gestures; empty (the default) for every gesture.
    - `segmentation`: how recordings are cut into repetitions: ``"motion"`` (the
      default, `segment_gestures` on every limb's motion) or, MSRC-12 only,
      ``"tags"`` (the dataset's annotation: one repetition per action point, from the
      midpoint with the previous one to the midpoint with the next;
      `io.tag_segments`).
    - `subjects`, `reps`, `seed`, `rate`: the simulator's.
    """

    source: str = "simulated"
    path: str = ""
    limbs: tuple[str, ...] = ("right_arm",)
    per_subject: bool = False
    gestures: tuple[int, ...] = ()
    segmentation: str = "motion"
    subjects: int = 3
    reps: int = 10
    seed: int = 0
    rate: float = 25.0


@dataclass(frozen=True)
class ResamplingConfig:
    """`n` samples per repetition, `spacing` ``"time"`` or ``"arclength"``, and the
    resampling spline's `boundary`."""

    n: int = 100
    spacing: str = "time"
    boundary: str = "not-a-knot"


@dataclass(frozen=True)
class PrimitivesConfig:
    """What to place: up to `k_max` primitives for every density kind in `densities`
    and every method in `methods`, any of `find_primitives`': ``"greedy"``,
    ``"local"``, ``"gradient"``, ``"exhaustive"`` (the optimum over all sample subsets:
    refused with a `ConfigError` naming the limit when its subsets for k = 1..k_max at
    N samples exceed `MAX_SUBSETS`, e.g. k_max > 4 at N = 100); `exhaustive_k` > 0
    adds the exhaustive optimum for k <= exhaustive_k where `methods` has no
    ``"exhaustive"``; `threshold` (NaN: none) stops early; `n_starts`, `solver` for
    the gradient method; `weights`: one per angle summing to 1, empty for `1/D` each.
    `allow_singular`: a gesture with fewer than `D + 1` repetitions has a singular
    covariance, so its ``"det"`` density would be set by `eps` alone; false (the
    default): such a gesture is named and left out (an error when nothing is left);
    true: it is used, its density regularised by `eps`."""

    k_max: int = 10
    densities: tuple[str, ...] = ("none", "det")
    methods: tuple[str, ...] = ("greedy", "local", "gradient")
    boundary: str = "natural"
    weights: tuple[float, ...] = ()
    threshold: float = math.nan
    exhaustive_k: int = 3
    n_starts: int = 8
    solver: str = "levenberg-marquardt"
    allow_singular: bool = False


@dataclass(frozen=True)
class OutputConfig:
    """`figures`: draw the figures (needs matplotlib, the ``plots`` extra);
    `figure_gesture`: the gesture of the reconstruction figures (Figs. 5 and 6);
    `figure_k`: the primitive counts shown there."""

    figures: bool = True
    figure_gesture: str = "move_left"
    figure_k: tuple[int, ...] = (2, 4, 8)


@dataclass(frozen=True)
class Config:
    """A whole experiment config; `segmentation` holds `SegmentParams` overrides."""

    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    segmentation: dict = field(default_factory=dict)
    resampling: ResamplingConfig = field(default_factory=ResamplingConfig)
    primitives: PrimitivesConfig = field(default_factory=PrimitivesConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    source_file: str = ""


CHOICES = {
    ("dataset", "source"): ("simulated", "recordings", "msrc12", "bvh", "dataset"),
    ("dataset", "limbs"): ("right_arm", "left_arm", "right_leg", "left_leg"),
    ("dataset", "segmentation"): ("motion", "tags"),
    ("resampling", "spacing"): ("time", "arclength"),
    ("resampling", "boundary"): BOUNDARIES,
    # each set of choices is defined once, as a Literal (`typing.get_args`)
    ("primitives", "densities"): DENSITIES,
    ("primitives", "methods"): METHODS,  # every method of find_primitives
    ("primitives", "boundary"): BOUNDARIES,
    ("primitives", "solver"): SOLVERS,
}
TABLES = {
    "dataset": DatasetConfig,
    "resampling": ResamplingConfig,
    "primitives": PrimitivesConfig,
    "output": OutputConfig,
}


_PLURAL = {str: "strings", int: "integers", float: "numbers", bool: "booleans"}


class _Scalar(typing.NamedTuple):
    """How a config value of one scalar type is read: whether TOML's value is one
    (`accepts`; a bool is no number), the type in words, and the value it becomes."""

    accepts: Callable[[object], bool]
    words: str
    convert: Callable[[typing.Any], typing.Any]


def _as_is(value):
    return value


_SCALARS = {
    bool: _Scalar(lambda v: isinstance(v, bool), "true or false", _as_is),
    int: _Scalar(lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer", _as_is),
    float: _Scalar(
        lambda v: isinstance(v, int | float) and not isinstance(v, bool), "a number", float
    ),
    str: _Scalar(lambda v: isinstance(v, str), "a string", _as_is),
}


def _coerce(value, kind, where: str):
    """`value` as the annotated type `kind` (a scalar of `_SCALARS` or a tuple of one),
    or a ConfigError naming `where`."""
    if typing.get_origin(kind) is tuple:
        inner = typing.get_args(kind)[0]
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list of {_PLURAL[inner]}, got {value!r}")
        return tuple(_coerce(v, inner, where) for v in value)
    scalar = _SCALARS.get(kind)
    if scalar is None:
        raise ConfigError(f"{where}: unsupported type {kind}")  # pragma: no cover
    if not scalar.accepts(value):
        raise ConfigError(f"{where}: expected {scalar.words}, got {value!r}")
    return scalar.convert(value)


def _check_choice(table: str, key: str, value, where: str) -> None:
    allowed = CHOICES.get((table, key))
    if allowed is None:
        return
    for v in value if isinstance(value, tuple) else (value,):
        if v not in allowed:
            raise ConfigError(f"{where}: expected one of {allowed}, got {v!r}")


def _build_table(table: str, raw: dict, base, origin: str):
    cls = TABLES[table]
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for key, value in raw.items():
        where = f"{origin}: [{table}] {key}"
        if (table, key) == ("dataset", "side"):
            raise ConfigError(
                f'{where}: replaced by limbs, e.g. limbs = ["{value}_arm"]'
                if value in ("left", "right")
                else f'{where}: replaced by limbs, e.g. limbs = ["right_arm"]'
            )
        if key not in known:
            raise ConfigError(f"{where}: unknown key; expected one of {sorted(known)}")
        value = _coerce(value, hints[key], where)
        _check_choice(table, key, value, where)
        values[key] = value
    return dataclasses.replace(base, **values)


def _build_segmentation(raw: dict, base: dict, origin: str) -> dict:
    params = SegmentParams
    hints = typing.get_type_hints(params)
    known = {f.name for f in dataclasses.fields(params)}
    out = dict(base)
    for key, value in raw.items():
        where = f"{origin}: [segmentation] {key}"
        if key not in known:
            raise ConfigError(f"{where}: unknown key; expected one of {sorted(known)}")
        out[key] = _coerce(value, hints[key], where)
    return out


def _check_sizes(cfg: Config, origin: str) -> None:
    """N within 4..10000, k_max within 1..N-2, some densities and methods."""
    p, r = cfg.primitives, cfg.resampling
    if not 4 <= r.n <= 10_000:
        raise ConfigError(f"{origin}: [resampling] n: expected 4..10000 samples, got {r.n}")
    if not 1 <= p.k_max <= r.n - 2:
        raise ConfigError(
            f"{origin}: [primitives] k_max: expected 1..N-2 = {r.n - 2}, got {p.k_max}"
        )
    if not p.densities or not p.methods:
        raise ConfigError(f"{origin}: [primitives] densities and methods must not be empty")


def _check_angles(cfg: Config, origin: str) -> None:
    """Distinct limbs, at least one; weights (if any) for their `D = 4 x L` angles,
    non-negative, summing to 1; the exhaustive and gradient counts in range."""
    p, d = cfg.primitives, cfg.dataset
    if not d.limbs or len(set(d.limbs)) != len(d.limbs):
        raise ConfigError(
            f"{origin}: [dataset] limbs: expected distinct limbs, at least one, got {list(d.limbs)}"
        )
    n_angles = 4 * len(d.limbs)
    if p.weights and (
        abs(sum(p.weights) - 1.0) > 1e-9 or len(p.weights) != n_angles or min(p.weights) < 0
    ):
        raise ConfigError(
            f"{origin}: [primitives] weights: expected {n_angles} non-negative "
            f"weights summing to 1 (4 per limb of {list(d.limbs)}), or none for "
            f"1/{n_angles} each, got {list(p.weights)}"
        )
    if p.exhaustive_k < 0 or p.n_starts < 1:
        raise ConfigError(
            f"{origin}: [primitives] exhaustive_k >= 0 and n_starts >= 1 "
            f"expected, got {p.exhaustive_k}, {p.n_starts}"
        )


def _check_dataset(cfg: Config, origin: str) -> None:
    """A path for every source but the simulated one, the simulator's counts positive,
    MSRC-12 gesture ids and tag segmentation only with the MSRC-12 source."""
    d = cfg.dataset
    if d.source != "simulated" and not d.path:
        raise ConfigError(f"{origin}: [dataset] path: source {d.source!r} needs a path")
    if d.subjects < 1 or d.reps < 1:
        raise ConfigError(f"{origin}: [dataset] subjects and reps must be positive")
    if d.gestures and (
        d.source != "msrc12"
        or len(set(d.gestures)) != len(d.gestures)
        or not all(1 <= g <= 12 for g in d.gestures)
    ):
        raise ConfigError(
            f"{origin}: [dataset] gestures: expected distinct MSRC-12 gesture "
            f'ids in 1..12 with source "msrc12" (empty for every gesture), '
            f"got {list(d.gestures)} with source {d.source!r}"
        )
    if d.segmentation == "tags" and d.source != "msrc12":
        raise ConfigError(
            f'{origin}: [dataset] segmentation: "tags" needs source '
            f'"msrc12" (its action points), got source {d.source!r}; '
            'expected "motion"'
        )


def _check_values(cfg: Config, origin: str) -> Config:
    """`cfg` if its values fit together, else the first `ConfigError` met, in this
    order: sizes, angles, dataset, the exhaustive search's limit."""
    for check in (_check_sizes, _check_angles, _check_dataset, _check_exhaustive):
        check(cfg, origin)
    return cfg


def variant_plan(cfg: Config) -> list[tuple[str, str, int]]:
    """The variants a config places, in order: `(method, density, k)`, every method of
    ``primitives.methods`` per density kind up to k_max, then, where `exhaustive_k` > 0
    and the methods have no ``"exhaustive"``, the exhaustive optimum per density kind
    up to min(k_max, exhaustive_k)."""
    p = cfg.primitives
    plan = [(m, kind, p.k_max) for kind in p.densities for m in p.methods]
    if p.exhaustive_k > 0 and "exhaustive" not in p.methods:
        plan += [("exhaustive", kind, min(p.k_max, p.exhaustive_k)) for kind in p.densities]
    return plan


def _check_exhaustive(cfg: Config, origin: str) -> None:
    """``"exhaustive"`` in the methods: its subsets for k = 1..k_max at the config's N
    within the search's limit (`_exhaustive.MAX_SUBSETS` per gesture), else an error
    naming the limit and the largest k_max that fits. (The `exhaustive_k` variant is
    checked where it is placed, as before.)"""
    p, n = cfg.primitives, cfg.resampling.n
    if "exhaustive" not in p.methods:
        return
    count = subset_count(n, p.k_max)
    if count <= MAX_SUBSETS:
        return
    fits = max((k for k in range(1, p.k_max) if subset_count(n, k) <= MAX_SUBSETS), default=0)
    how = (
        f"k_max <= {fits} fits at N = {n}: lower primitives.k_max, or leave "
        f'"exhaustive" out of methods and set primitives.exhaustive_k = {fits} for the '
        f"optimum up to k = {fits} beside the other methods' k_max"
        if fits
        else f"no k_max fits at N = {n}: lower resampling.n"
    )
    raise ConfigError(
        f'{origin}: [primitives] methods: "exhaustive" with k_max = '
        f"{p.k_max} at N = {n} evaluates {count:,} subsets of the N - 2 = "
        f"{n - 2} inner samples per gesture, over the exhaustive search's limit "
        f"of {MAX_SUBSETS:,}; {how}"
    )


def merge_config(raw: dict, origin: str = "<config>", base: Config | None = None) -> Config:
    """`base` (default: the defaults) with the tables of the parsed TOML mapping `raw`
    applied: every key and its type is checked (errors name `origin`), the values
    together are not; `check_config` does that on the result."""
    base = base or Config()
    fields = {}
    for table, content in raw.items():
        if table not in (*TABLES, "segmentation"):
            raise ConfigError(
                f"{origin}: [{table}]: unknown table; expected one of "
                f"{sorted([*TABLES, 'segmentation'])}"
            )
        if not isinstance(content, dict):
            raise ConfigError(f"{origin}: {table}: expected a table [{table}]")
        if table == "segmentation":
            fields[table] = _build_segmentation(content, base.segmentation, origin)
        else:
            fields[table] = _build_table(table, content, getattr(base, table), origin)
    return dataclasses.replace(base, **fields)


def check_config(cfg: Config, origin: str = "<config>") -> Config:
    """`cfg` if its values fit together (k_max within N, weights for D angles, ...),
    else a `ConfigError` naming `origin`."""
    return _check_values(cfg, origin)


def build_config(raw: dict, origin: str = "<config>", base: Config | None = None) -> Config:
    """A validated `Config` from a parsed TOML mapping (`origin` names it in errors)."""
    return check_config(merge_config(raw, origin, base), origin)


def read_config_file(path: str | Path) -> dict:
    """The parsed TOML mapping of a config file, or a `ConfigError` naming it."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the config ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not a text file (byte {err.start} is not UTF-8)") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML ({err})") from None


def load_config(path: str | Path, overrides: Sequence[str] = ()) -> Config:
    """Read a TOML config and apply ``table.key=value`` overrides, then check the values
    of the result as a whole (the file alone need not be consistent, the result must)."""
    return read_config(path, overrides)[0]


class ConfigTable(typing.NamedTuple):
    """A table a command reads beside the experiment's (``[recognition]``), the value it
    becomes given by three functions:

    - `merge(raw, origin, base)`: `base` (None: the defaults) with the mapping `raw`
      applied, each key and its type checked (errors name `origin`);
    - `check(value, origin)`: `value` if its values fit together, else a `ConfigError`;
    - `schema(key)`: ``(type, default)`` of a key, None for one it does not have (for
      the errors of ``table.key=value`` overrides, `parse_overrides`).
    """

    merge: Callable[[dict, str, typing.Any], typing.Any]
    check: Callable[[typing.Any, str], typing.Any]
    schema: Callable[[str], tuple[typing.Any, object] | None]


def read_config(
    path: str | Path,
    overrides: Sequence[str] = (),
    tables: Mapping[str, ConfigTable] | None = None,
    check: bool = True,
) -> tuple[Config, dict[str, typing.Any]]:
    """The one reader of config files: the TOML read (`read_config_file`), the experiment
    tables merged (`merge_config`) and each table of `tables` (name -> `ConfigTable`;
    optional in the file) by its own `merge`; then the ``table.key=value`` overrides
    applied together (`apply_table_overrides`) and, with `check`, the result checked as a
    whole, errors naming the file and the overrides (`check` False: not yet, for more
    overrides). Returns the `Config` and each extra table's value by name."""
    path = Path(path)
    tables = tables or {}
    raw = read_config_file(path)
    own = {name: raw.pop(name, {}) for name in tables}
    for name, content in own.items():
        if not isinstance(content, dict):
            raise ConfigError(f"{path}: {name}: expected a table [{name}]")
    cfg = dataclasses.replace(merge_config(raw, str(path)), source_file=str(path.resolve()))
    values = {name: t.merge(own[name], str(path), None) for name, t in tables.items()}
    cfg, values = apply_table_overrides(cfg, values, overrides, tables, check=False)
    if check:
        return check_tables(cfg, values, tables, override_origin(overrides, str(path)))
    return cfg, values


def check_tables(
    cfg: Config,
    values: dict[str, typing.Any],
    tables: Mapping[str, ConfigTable],
    origin: str,
) -> tuple[Config, dict[str, typing.Any]]:
    """The experiment config and each extra table checked as a whole, errors naming
    `origin`."""
    cfg = check_config(cfg, origin)
    return cfg, {name: tables[name].check(v, origin) for name, v in values.items()}


def apply_table_overrides(
    cfg: Config,
    values: dict[str, typing.Any],
    overrides: Sequence[str],
    tables: Mapping[str, ConfigTable],
    check: bool = True,
) -> tuple[Config, dict[str, typing.Any]]:
    """``table.key=value`` overrides split by table, those of each extra table applied to
    its value and the others to `cfg`, all together; then (`check`, where there are
    overrides) the result checked as a whole, so ``recognition.k_max=3
    recognition.table_k=3`` is one consistent change."""
    values = dict(values)
    rest = list(overrides)
    for name, table in tables.items():
        mine = [o for o in rest if o.strip().startswith(f"{name}.")]
        rest = [o for o in rest if not o.strip().startswith(f"{name}.")]
        schema = table.schema
        raw = parse_overrides(
            mine, schema=lambda t, k, n=name, f=schema: f(k) if t == n else None
        ).get(name, {})
        if raw:
            values[name] = table.merge(raw, override_origin(mine), values[name])
    cfg = merge_overrides(cfg, rest)
    if check and overrides:
        return check_tables(cfg, values, tables, override_origin(overrides))
    return cfg, values


def parse_overrides(overrides: Sequence[str], schema=None) -> dict[str, dict]:
    """``table.key=value`` strings as a mapping ``{table: {key: value}}`` (a later
    override of the same key wins); a value is read as TOML, or as a string when it is
    not TOML (``dataset.source=msrc12``).

    `schema(table, key)` gives a key's `(type, default)` (None for a key it does not
    know; default: the experiment tables', `override_schema`): a value of another type
    is a `ConfigError` naming the type and showing the TOML to write, e.g.
    ``primitives.methods=["greedy","local"]`` for ``primitives.methods=greedy,local``
    (unknown keys are named where the mapping is applied)."""
    schema = schema or override_schema
    raw: dict[str, dict] = {}
    for item in overrides:
        key, sep, text = item.partition("=")
        table, dot, name = key.strip().partition(".")
        if not sep or not dot or not name or not table:
            raise ConfigError(
                f"override {item!r}: expected table.key=value, "
                f"e.g. primitives.k_max=6{_table_hint(key.strip(), text)}"
            )
        name = name.strip()
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        known = schema(table, name)
        if known is not None:
            kind, default = known
            where = f"override {item!r}: [{table}] {name}"
            try:
                _coerce(value, kind, where)
            except ConfigError as err:
                hint = _toml_hint(f"{table}.{name}", kind, default, text)
                raise ConfigError(f"{err}; {hint}") from None
        raw.setdefault(table, {})[name] = value
    return raw


def override_schema(table: str, key: str) -> tuple[typing.Any, object] | None:
    """`(type, default)` of the experiment config's `table.key`, None if it has none."""
    if table == "segmentation":
        cls = SegmentParams
    elif table in TABLES:
        cls = TABLES[table]
    else:
        return None
    hints = typing.get_type_hints(cls)
    return (hints[key], getattr(cls(), key)) if key in hints else None


def _table_hint(key: str, text: str) -> str:
    """For an override without its table (``methods=[greedy]``): the table(s) that have
    the key, with the override as it should read."""
    schemas = {t: found for t in (*TABLES, "segmentation") if (found := override_schema(t, key))}
    tables = list(schemas)
    if not tables:
        return ""
    kind, default = schemas[tables[0]]
    example = f"{tables[0]}.{key}={_toml_example(kind, default, text)}"
    also = f" (also a key of [{'], ['.join(tables[1:])}])" if tables[1:] else ""
    return f"; {key} is a key of [{tables[0]}]{also}: {_quoted(example)}"


def _toml_hint(key: str, kind, default, text: str) -> str:
    """How an override of `key` (annotated type `kind`) should read: its type in words
    and the TOML value, built from what was written where it can be."""
    return (
        f"{key} is {_type_words(kind)}, written in TOML: "
        f"{_quoted(f'{key}={_toml_example(kind, default, text)}')}"
    )


def _quoted(example: str) -> str:
    if not any(c in example for c in "[]\"' (){}*?$"):
        return example
    return f"{example} (quote it in the shell: '{example}')"


def _type_words(kind) -> str:
    if typing.get_origin(kind) is tuple:
        inner = typing.get_args(kind)[0]
        return f"a list of {_PLURAL[inner]}"
    return _SCALARS[kind].words


def _toml_example(kind, default, text: str) -> str:
    """A TOML value of type `kind` from the override's `text` (``greedy,local`` ->
    ``["greedy","local"]``), else from the key's `default`."""
    if typing.get_origin(kind) is tuple:
        inner = typing.get_args(kind)[0]
        pieces = [p.strip().strip("'\"") for p in text.strip().strip("[]()").split(",")]
        examples = [_scalar_example(inner, p, None) for p in pieces if p]
        items = [x for x in examples if x is not None]
        if not items or len(items) < len(examples):
            items = [_toml_value(v) for v in default] or [
                _scalar_example(inner, "", None) or _PLACEHOLDER[inner]
            ]
        return "[" + ",".join(items) + "]"
    return _scalar_example(kind, text.strip().strip("'\""), default) or _PLACEHOLDER[kind]


_PLACEHOLDER = {bool: "true", int: "1", float: "0.5", str: '"name"'}


def _scalar_example(kind, text: str, default) -> str | None:
    """`text` as a TOML value of type `kind` when it reads as one, else `default` as
    TOML (None: no default)."""
    if kind is str and text:
        return _toml_value(text)
    if kind is bool and text.lower() in ("true", "false"):
        return text.lower()
    if kind in (int, float):
        try:
            number = int(text) if kind is int else float(text)
        except ValueError:
            pass
        else:
            return _toml_value(number)
    if default is None or (isinstance(default, float) and math.isnan(default)):
        return None
    return _toml_value(default)


def override_origin(overrides: Sequence[str], base: str = "") -> str:
    """How errors name a config and its overrides: ``"override 'a=1' 'b=2'"``, after the
    file's name when there is one."""
    text = "override " + " ".join(repr(o) for o in overrides) if overrides else ""
    return " with ".join(p for p in (base, text) if p) or "<config>"


def merge_overrides(cfg: Config, overrides: Sequence[str]) -> Config:
    """`cfg` with the overrides applied, each key checked, the values not yet together."""
    raw = parse_overrides(overrides)
    return merge_config(raw, override_origin(overrides), base=cfg) if raw else cfg


def apply_overrides(cfg: Config, overrides: Sequence[str]) -> Config:
    """Apply ``table.key=value`` overrides with the file's validation: all together, then
    the result checked as a whole (so ``dataset.source=msrc12 dataset.path=...`` is one
    consistent change)."""
    if not overrides:
        return cfg
    return check_config(merge_overrides(cfg, overrides), override_origin(overrides))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def config_to_toml(cfg: Config) -> str:
    """The resolved config as TOML text (every key, defaults included)."""
    lines = [f"# resolved from {cfg.source_file or 'defaults'}"]
    for table in ("dataset", "segmentation", "resampling", "primitives", "output"):
        lines.append(f"\n[{table}]")
        values = (
            cfg.segmentation if table == "segmentation" else dataclasses.asdict(getattr(cfg, table))
        )
        for key, value in values.items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def resolve_path(cfg: Config, path: str) -> Path:
    """A dataset path from a config, relative to the config file's folder."""
    p = Path(path).expanduser()
    if not p.is_absolute() and cfg.source_file:
        p = Path(cfg.source_file).parent / p
    return p
