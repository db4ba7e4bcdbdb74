"""The ``[recognition]`` table of a config: `RecognitionConfig`, its keys' types and
choices, their checks, and the config file read with it.

    RecognitionConfig                      the settings of the experiment (every key optional)
    load_recognition_config(path, ...)     a config file's experiment tables and its
                                           ``[recognition]`` table, overrides applied
    apply_recognition_overrides(...)       ``table.key=value`` overrides, ``recognition.*``
                                           included, applied together
    config_for_data(path)                  the default config of a data folder
    recognition_toml(cfg, rcfg)            the resolved config as TOML

The file is read by the experiment's one loader (`gesture_prims._config.read_config`),
with ``[recognition]`` as a table of its own (`RECOGNITION_TABLE`).
"""

import dataclasses
import math
import typing
from dataclasses import dataclass
from pathlib import Path

from .._config import (
    Config,
    ConfigError,
    ConfigTable,
    DatasetConfig,
    _coerce,
    _toml_value,
    apply_table_overrides,
    check_tables,
    config_to_toml,
    read_config,
)
from .._errors import InputError
from .._validate import check_int
from ._learn import STARTS
from ._model import DENSITIES, METHODS, METRICS


@dataclass(frozen=True)
class RecognitionConfig:
    """The ``[recognition]`` table of a config (every key optional).

    - `k_max`: primitives per class, k = 1..k_max evaluated.
    - `methods`, `densities`: the placement variants (every combination).
    - `uniform`: also evaluate k evenly spaced times (a placement control).
    - `tolerance`, `n_offsets`, `shrinkage`, `min_std`, `reject_quantile`, `reject_scale`,
      `n_starts`: as for `fit`.
    - `trajectory`: the full-trajectory Mahalanobis baseline (without a time tolerance, and
      with `tolerance`).
    - `dtw`, `dtw_band`: the 1-NN DTW baseline on the raw segments; band NaN = none.
    - `dtw_step`: DTW on every `dtw_step`-th frame of the raw segments (1: every frame;
      2 halves Kinect's 30 Hz and costs a quarter).
    - `learn_start`: the placement ``"learned"`` starts from (`Learned.start`).
    - `learn_max_steps`: its BFGS iterations per k after the coordinate search
      (`Learned.max_steps`; 0: the coordinate search only, which on 16 angles avoids a
      BFGS compile of many minutes).
    - `neighbours`: how each placement's models score (`fit`'s `neighbours`): 0 the
      Gaussian class model, n >= 1 the n nearest training repetitions; every entry is a
      variant (``uniform 1-NN``).
    - `metric`: the metric of the nearest-repetition distance (`fit`'s `metric`):
      ``"pooled"`` (the within-class covariance pooled over the classes) or ``"class"``.
    - `select_neighbours`, `select_shrinkage`, `select_folds`: where `select_neighbours`
      is not empty, each placement is also scored by the nearest repetitions with the
      count (one of `select_neighbours`) and the metric's shrinkage (one of
      `select_shrinkage`) chosen in each fold by `select_neighbours` over
      `select_folds` groups of its training subjects, at `table_k`, and used at every k
      (``... selected-NN``; the test people never take part in the choice).
    - `table_k`: the k of the confusion matrices, open-set and streaming checks.
    - `open_set`: leave each class out of training in turn and count its rejections.
    - `stream`, `stream_method`, `stream_density`, `stream_hop_s`: run the held-out
      subjects' whole recordings through a `StreamRecogniser`.
    - `folds`: folds by repetition when there are fewer than two subjects.
    - `protocol`: ``"loso"`` (leave one subject out) or ``"person_folds"``
      (`n_person_folds` folds of people, fixed by their sorted ids: `person_folds`).
    - `n_person_folds`: the folds of ``"person_folds"`` (5 in Lehrmann et al. 2014).
    - `figure`: draw recognition.png (matplotlib).
    """

    k_max: int = 10
    methods: tuple[str, ...] = ("greedy", "local", "gradient")
    densities: tuple[str, ...] = ("none", "det")
    uniform: bool = True
    tolerance: float = 0.05
    n_offsets: int = 11
    shrinkage: float = 0.1
    min_std: float = 1.0
    reject_quantile: float = 0.99
    reject_scale: float = 1.5
    n_starts: int = 8
    learn_start: str = "local"
    learn_max_steps: int = 16
    neighbours: tuple[int, ...] = (0,)
    metric: str = "pooled"
    select_neighbours: tuple[int, ...] = ()
    select_shrinkage: tuple[float, ...] = (0.1, 0.5, 0.9, 1.0)
    select_folds: int = 5
    trajectory: bool = True
    dtw: bool = True
    dtw_band: float = math.nan
    dtw_step: int = 1
    table_k: int = 6
    open_set: bool = True
    stream: bool = True
    stream_method: str = "local"
    stream_density: str = "det"
    stream_hop_s: float = 0.5
    folds: int = 3
    protocol: str = "loso"
    n_person_folds: int = 5
    figure: bool = True

    def __post_init__(self):
        # the count every table and fit is sized by: a positive integer, not a bool; the
        # values together are checked by `check_recognition`
        check_int("k_max", self.k_max, 1, 50)


# uniform times are the `uniform` switch, not a method of the list
_CHOICES = {
    "methods": tuple(m for m in METHODS if m != "uniform"),
    "densities": DENSITIES,
    "stream_method": METHODS,
    "stream_density": DENSITIES,
    "protocol": ("loso", "person_folds"),
    "learn_start": STARTS,
    "metric": METRICS,
}


def merge_recognition(
    raw: dict, origin: str, base: RecognitionConfig | None = None
) -> RecognitionConfig:
    """`base` with a ``[recognition]`` mapping applied, each key and its type checked (errors
    name `origin`); `check_recognition` checks the values together."""
    base = base or RecognitionConfig()
    hints = typing.get_type_hints(RecognitionConfig)
    values = {}
    for key, value in raw.items():
        where = f"{origin}: [recognition] {key}"
        if key not in hints:
            raise ConfigError(f"{where}: unknown key; expected one of {sorted(hints)}")
        value = _coerce(value, hints[key], where)
        for v in value if isinstance(value, tuple) else (value,):
            if key in _CHOICES and v not in _CHOICES[key]:
                raise ConfigError(f"{where}: expected one of {_CHOICES[key]}, got {v!r}")
        values[key] = value
    try:
        return dataclasses.replace(base, **values)
    except InputError as err:
        raise ConfigError(f"{origin}: [recognition] {err} (1 <= table_k <= k_max <= 50)") from None


def check_recognition(rc: RecognitionConfig, origin: str) -> RecognitionConfig:
    """`rc` if its values fit together, else a `ConfigError` naming `origin`."""
    _check_sizes(rc, origin)
    _check_neighbours(rc, origin)
    return rc


def _check_sizes(rc: RecognitionConfig, origin: str) -> None:
    """The counts, the fit's settings, the protocol and the DTW step."""
    if not 1 <= rc.k_max <= 50 or not 1 <= rc.table_k <= rc.k_max:
        raise ConfigError(
            f"{origin}: [recognition] expected 1 <= table_k <= k_max <= 50, got "
            f"table_k = {rc.table_k}, k_max = {rc.k_max}"
        )
    if not 0 <= rc.tolerance < 0.5 or rc.n_offsets < 1 or rc.n_starts < 1 or rc.folds < 2:
        raise ConfigError(
            f"{origin}: [recognition] expected 0 <= tolerance < 0.5, n_offsets, "
            "n_starts >= 1 and folds >= 2"
        )
    if (
        not 0 <= rc.shrinkage <= 1
        or rc.min_std < 0
        or not 0 < rc.reject_quantile <= 1
        or not rc.reject_scale > 0
    ):
        raise ConfigError(
            f"{origin}: [recognition] expected shrinkage in [0, 1], min_std >= 0, "
            "reject_quantile in (0, 1], reject_scale > 0"
        )
    if rc.protocol not in _CHOICES["protocol"]:
        raise ConfigError(
            f"{origin}: [recognition] protocol: expected one of "
            f"{_CHOICES['protocol']}, got {rc.protocol!r}"
        )
    if not 1 <= rc.dtw_step <= 100:
        raise ConfigError(
            f"{origin}: [recognition] dtw_step: expected 1..100 (every n-th "
            f"frame), got {rc.dtw_step}"
        )


def _check_neighbours(rc: RecognitionConfig, origin: str) -> None:
    """The nearest-repetition counts and their selection, the learning steps and the
    folds of people."""
    if (
        not rc.neighbours
        or len(set(rc.neighbours)) != len(rc.neighbours)
        or any(isinstance(n, bool) or not 0 <= n <= 1000 for n in rc.neighbours)
    ):
        raise ConfigError(
            f"{origin}: [recognition] neighbours: expected distinct integers "
            f"0..1000 (0: the Gaussian model), got {list(rc.neighbours)}"
        )
    if len(set(rc.select_neighbours)) != len(rc.select_neighbours) or any(
        isinstance(n, bool) or not 1 <= n <= 1000 for n in rc.select_neighbours
    ):
        raise ConfigError(
            f"{origin}: [recognition] select_neighbours: expected distinct "
            f"integers 1..1000 to choose from, got {list(rc.select_neighbours)}"
        )
    if not rc.select_shrinkage or any(not 0 <= s <= 1 for s in rc.select_shrinkage):
        raise ConfigError(
            f"{origin}: [recognition] select_shrinkage: expected values in "
            f"[0, 1] to choose from, got {list(rc.select_shrinkage)}"
        )
    if isinstance(rc.select_folds, bool) or not 2 <= rc.select_folds <= 1000:
        raise ConfigError(
            f"{origin}: [recognition] select_folds: expected 2..1000 groups "
            f"of training subjects, got {rc.select_folds}"
        )
    if isinstance(rc.learn_max_steps, bool) or not 0 <= rc.learn_max_steps <= 10000:
        raise ConfigError(
            f"{origin}: [recognition] learn_max_steps: expected 0..10000 BFGS "
            f"iterations, got {rc.learn_max_steps}"
        )
    if not 2 <= rc.n_person_folds <= 1000:
        raise ConfigError(
            f"{origin}: [recognition] n_person_folds: expected 2..1000 folds "
            f"of people, got {rc.n_person_folds}"
        )


def recognition_config(
    raw: dict, origin: str, base: RecognitionConfig | None = None
) -> RecognitionConfig:
    """A validated `RecognitionConfig` from a ``[recognition]`` mapping."""
    return check_recognition(merge_recognition(raw, origin, base), origin)


def _recognition_schema(key: str) -> tuple[typing.Any, object] | None:
    """`(type, default)` of ``recognition.key`` for the override errors
    (`parse_overrides`), None for a key it does not have."""
    hints = typing.get_type_hints(RecognitionConfig)
    return (hints[key], getattr(RecognitionConfig(), key)) if key in hints else None


RECOGNITION_TABLE = ConfigTable(merge_recognition, check_recognition, _recognition_schema)
"""The ``[recognition]`` table for the config reader (`gesture_prims._config.read_config`)."""
_TABLES = {"recognition": RECOGNITION_TABLE}


def load_recognition_config(
    path, overrides=(), check: bool = True
) -> tuple[Config, RecognitionConfig]:
    """Read a TOML config: the experiment tables of `gesture_prims._config` plus an
    optional ``[recognition]`` table; ``table.key=value`` overrides, ``recognition.*``
    included, are applied together with the file and the result is checked as a whole
    (`check` False: not yet, for more overrides; see `check_recognition_configs`). The
    experiment's one reader (`read_config`) with the table `RECOGNITION_TABLE`."""
    cfg, tables = read_config(path, overrides, _TABLES, check=check)
    return cfg, tables["recognition"]


def check_recognition_configs(
    cfg: Config, rcfg: RecognitionConfig, origin: str
) -> tuple[Config, RecognitionConfig]:
    """Both configs checked as a whole, errors naming `origin`."""
    cfg, tables = check_tables(cfg, {"recognition": rcfg}, _TABLES, origin)
    return cfg, tables["recognition"]


def apply_recognition_overrides(
    cfg: Config, rcfg: RecognitionConfig, overrides, check: bool = True
) -> tuple[Config, RecognitionConfig]:
    """Split ``recognition.key=value`` overrides from the others and apply them all
    together; then (`check`) the result is checked as a whole, so
    ``recognition.k_max=3 recognition.table_k=3`` is one consistent change
    (`apply_table_overrides`)."""
    cfg, tables = apply_table_overrides(cfg, {"recognition": rcfg}, overrides, _TABLES, check)
    return cfg, tables["recognition"]


def config_for_data(path: Path) -> Config:
    """A default config reading the data folder `path`: a saved dataset (dataset.npz), a
    recordings folder (manifest.csv) or an MSRC-12 folder (.csv + .tagstream)."""
    path = Path(path).resolve()
    if not path.is_dir():
        raise InputError(f"{path}: expected a TOML config file or a data folder")
    if (path / "dataset.npz").is_file():  # gesture_prims.io.save_dataset
        source = "dataset"
    elif (path / "manifest.csv").is_file():
        source = "recordings"
    elif any(path.glob("*.tagstream")):
        source = "msrc12"
    else:
        raise InputError(
            f"{path}: not a data folder; expected a recordings folder with "
            "manifest.csv, MSRC-12 .csv/.tagstream files or a saved dataset "
            "(dataset.npz)"
        )
    return Config(dataset=DatasetConfig(source=source, path=str(path)), source_file="")


def recognition_toml(cfg: Config, rcfg: RecognitionConfig) -> str:
    """The resolved config, the ``[recognition]`` table included."""
    lines = [config_to_toml(cfg).rstrip("\n"), "", "[recognition]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in dataclasses.asdict(rcfg).items()]
    return "\n".join(lines) + "\n"


def _check_cfg(cfg) -> None:
    if not isinstance(cfg, Config):
        raise InputError(
            f"cfg: expected a Config (from load_config or "
            f"load_recognition_config), got {type(cfg).__name__}"
        )


def _check_rcfg(rcfg) -> None:
    if not isinstance(rcfg, RecognitionConfig):
        raise InputError(
            f"rcfg: expected a RecognitionConfig (from "
            f"load_recognition_config), got {type(rcfg).__name__}"
        )
