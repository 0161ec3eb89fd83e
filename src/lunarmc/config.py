"""Study configuration: YAML loading, ``--set`` overrides and schema validation.

The one schema is ``workflow/schemas/config.schema.yaml`` (JSON Schema written in
YAML); Snakemake's ``validate`` and this module both use it, so the CLI and the
workflow accept exactly the same configs. Validation fills in the schema defaults.

Relative data paths in a config may use ``{data_dir}``, which expands to
``paths.data_dir`` (default ``../shared/data``; the environment variable
``LUNARMC_DATA_DIR`` overrides it). Relative paths are taken from the current
working directory (the repository root when run through ``make``/Snakemake).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import re
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from lunarmc.errors import ConfigError

SCHEMA_NAME = "config.schema.yaml"


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-15`` and ``4902.8e9`` as floats (YAML 1.2 style) and
    rejects a key repeated in one mapping (PyYAML would silently keep the last value)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    continue  # reported by the base class
                if key in seen:
                    mark = key_node.start_mark
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (first at line {seen[key] + 1}; YAML keeps only the "
                                    "last, so one of them is a mistake)", mark)
                seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+][0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def yaml_load(stream):
    """Parse YAML with the float rules above (used for configs, overrides and the schema)."""
    return yaml.load(stream, Loader=_Loader)


def schema_path() -> Path:
    """Locate the config schema: inside an installed wheel, or in the source tree."""
    here = Path(__file__).resolve().parent
    candidates = [
        here / "_schema" / SCHEMA_NAME,
        here.parents[1] / "workflow" / "schemas" / SCHEMA_NAME,
    ]
    env = os.environ.get("LUNARMC_SCHEMA")
    if env:
        candidates.insert(0, Path(env))
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError("", f"schema file {SCHEMA_NAME} not found (looked in {', '.join(map(str, candidates))})")


@lru_cache(maxsize=1)
def load_schema() -> dict:
    with open(schema_path(), encoding="utf-8") as fh:
        return yaml_load(fh)


def _dotted(path: Iterable[Any]) -> str:
    return ".".join(str(p) for p in path)


def _validator_with_defaults():
    """A Draft 2020-12 validator that also fills in ``default`` values (as Snakemake does)."""
    from jsonschema import Draft202012Validator, validators

    base = Draft202012Validator

    def set_defaults(validator, properties, instance, schema):
        if isinstance(instance, dict):
            for prop, sub in properties.items():
                if isinstance(sub, dict) and "default" in sub and prop not in instance:
                    instance[prop] = copy.deepcopy(sub["default"])
        yield from base.VALIDATORS["properties"](validator, properties, instance, schema)

    return validators.extend(base, {"properties": set_defaults})


def _check_finite(node: Any, path: list) -> None:
    """Every number of a config must be finite (the schema's ``number`` admits NaN and inf)."""
    if isinstance(node, dict):
        for k, v in node.items():
            _check_finite(v, path + [k])
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_finite(v, path + [i])
    elif isinstance(node, float) and not math.isfinite(node):
        raise ConfigError(_dotted(path), f"expected a finite number, got {node!r}")


def validate_config(cfg: dict, _scenario_overrides: bool = True) -> dict:
    """Validate ``cfg`` in place against the schema (filling defaults) and return it.

    Then the semantic checks (:mod:`lunarmc.config_checks`, registered by each mission) run,
    and every Monte Carlo scenario's own config (the study config with the scenario's
    ``overrides`` applied) is validated the same way, so a bad override is reported here,
    naming the scenario, not in its chunk job.

    Raises
    ------
    ConfigError
        naming the dotted path of the first offending field (an unknown key is
        reported at its own path).
    """
    if not isinstance(cfg, dict):
        raise ConfigError("", f"expected a mapping at the top level, got a {type(cfg).__name__}")
    _check_finite(cfg, [])
    schema = load_schema()
    cls = _validator_with_defaults()
    # Fill defaults first in a loop: nested objects that get defaulted must be
    # validated (and themselves filled) too, which one pass already does.
    errors = sorted(cls(schema).iter_errors(cfg), key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path))))
    if errors:
        err = errors[0]
        path = list(err.absolute_path)
        if err.validator == "additionalProperties":
            extra = sorted(set(err.instance) - set(err.schema.get("properties", {})))
            key = extra[0] if extra else "?"
            allowed = ", ".join(sorted(err.schema.get("properties", {})))
            raise ConfigError(_dotted(path + [key]), f"unknown key (allowed here: {allowed})")
        if err.validator == "required":
            missing = err.message.split("'")[1] if "'" in err.message else err.message
            raise ConfigError(_dotted(path + [missing]), "required field is missing")
        raise ConfigError(_dotted(path), err.message)
    _check_semantics(cfg)
    if _scenario_overrides:
        _check_scenario_overrides(cfg)
    return cfg


def _check_scenario_overrides(cfg: dict) -> None:
    """Validate each scenario's config (the study config with its overrides) by the same rules."""
    for i, sc in enumerate((cfg.get("montecarlo") or {}).get("scenarios") or []):
        if not sc.get("overrides"):
            continue
        where = f"montecarlo.scenarios.{i}.overrides"
        try:
            validate_config(apply_overrides(copy.deepcopy(cfg), sc["overrides"]), _scenario_overrides=False)
        except ConfigError as exc:
            raise ConfigError(where, f"scenario {sc.get('name')!r}: {exc}") from None


def _check_semantics(cfg: dict) -> None:
    """Checks JSON Schema cannot express; extended by the mission modules."""
    from lunarmc import config_checks

    config_checks.check_all(cfg)


def parse_override(item: str) -> tuple[list[str], Any]:
    """Parse ``dotted.key=value`` (value as YAML) into (path, value)."""
    if "=" not in item:
        raise ConfigError(item, "override must look like dotted.key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(key, "override key must be a non-empty dotted path")
    try:
        value = yaml_load(raw) if raw.strip() != "" else None
    except yaml.YAMLError as exc:
        raise ConfigError(key, f"override value {raw!r} is not valid YAML: {_yaml_error_line(exc)}") from None
    return key.split("."), value


def apply_overrides(cfg: dict, overrides: Iterable[str]) -> dict:
    """Apply ``--set`` overrides in order; list items may be addressed by index."""
    for item in overrides or ():
        path, value = parse_override(item)
        node: Any = cfg
        for i, part in enumerate(path[:-1]):
            if isinstance(node, list):
                try:
                    node = node[int(part)]
                except (ValueError, IndexError):
                    raise ConfigError(_dotted(path[: i + 1]), f"no list item {part!r}") from None
                continue
            if part not in node or node[part] is None:
                node[part] = {}
            elif not isinstance(node[part], (dict, list)):
                raise ConfigError(_dotted(path[: i + 1]), "is not a mapping, cannot set a sub-key")
            node = node[part]
        last = path[-1]
        if isinstance(node, list):
            try:
                node[int(last)] = value
            except (ValueError, IndexError):
                raise ConfigError(_dotted(path), f"no list item {last!r}") from None
        else:
            node[last] = value
    return cfg


def _yaml_error_line(exc: yaml.YAMLError) -> str:
    """One line for a YAML error: problem and line/column."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return f"{problem}{where}"


def read_yaml(path: str | os.PathLike) -> dict:
    """Read a study config file strictly: it must exist, be a UTF-8 text file holding a YAML
    mapping at the top level (an empty file is an error: write ``{}`` for all defaults), with
    no key repeated in a mapping. Raises :class:`ConfigError` naming the file."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError("", f"config file {str(p)!r} is a folder, expected a YAML file")
    if not p.is_file():
        raise ConfigError("", f"config file {str(p)!r} does not exist")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError("", f"config file {str(p)!r} cannot be read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError("", f"config file {str(p)!r} is not a text file (not UTF-8), expected YAML") from None
    if "\x00" in text:
        raise ConfigError("", f"config file {str(p)!r} is not a text file (holds NUL bytes), expected YAML")
    try:
        data = yaml_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError("", f"config file {str(p)!r} is not valid YAML: {_yaml_error_line(exc)}") from None
    if data is None:
        raise ConfigError("", f"config file {str(p)!r} is empty; a study config is a YAML mapping "
                              "(write {} for all defaults)")
    if not isinstance(data, dict):
        raise ConfigError("", f"config file {str(p)!r} must hold a mapping at the top level "
                              f"(found {type(data).__name__})")
    bad = [k for k in data if not isinstance(k, str)]
    if bad:
        raise ConfigError(str(bad[0]), f"config file {str(p)!r}: top-level keys must be names, got {bad[0]!r}")
    return data


def load_config(path: str | os.PathLike | None = None, overrides: Iterable[str] = ()) -> dict:
    """Read a YAML config (or start from the schema defaults), apply overrides, validate."""
    cfg = read_yaml(path) if path is not None else {}
    apply_overrides(cfg, overrides)
    return validate_config(cfg)


#: The study config the workflow reads when Snakemake gets no ``--configfile``.
DEFAULT_STUDY_CONFIG = "config/default.yaml"


def _typed_leaves(node: Any) -> Any:
    """Snakemake parses nested ``--config`` values with YAML's BaseLoader (every leaf a string):
    re-read each string leaf as YAML with this module's loader, as ``--set`` does."""
    if isinstance(node, dict):
        return {k: _typed_leaves(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_typed_leaves(v) for v in node]
    if isinstance(node, str):
        try:
            return yaml_load(node) if node.strip() else node
        except yaml.YAMLError:
            return node
    return node


def merge_config(base: dict, over: Mapping) -> dict:
    """Merge ``over`` onto ``base`` in place: mappings recursively, anything else replaced (the
    rule of Snakemake's ``--config``)."""
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(base.get(k), dict):
            merge_config(base[k], v)
        else:
            base[k] = copy.deepcopy(v)
    return base


def workflow_config(configfiles: Iterable[str | os.PathLike] = (), cli_config: Mapping | None = None,
                    default_file: str | os.PathLike = DEFAULT_STUDY_CONFIG) -> tuple[dict, Path]:
    """The config the Snakemake workflow runs: exactly what ``lunarmc config show --config FILE``
    gives for the same file.

    ``FILE`` is the one ``--configfile`` given to Snakemake (more than one is an error: the CLI
    reads one file), else ``default_file``. It is read with :func:`read_yaml` (strict: no
    duplicate keys, not empty) and nothing else is merged in (Snakemake alone would merge a
    ``--configfile`` onto the Snakefile's own ``configfile:``). Snakemake's ``--config
    key=value`` entries (``cli_config``, already parsed by Snakemake) are merged onto it
    recursively, their string leaves typed as YAML like ``--set`` values; then the result is
    validated (:func:`validate_config`).

    Returns
    -------
    (dict, pathlib.Path)
        The validated config and the file it was read from.
    """
    files = [Path(f) for f in configfiles or ()]
    if len(files) > 1:
        raise ConfigError("", f"give one --configfile (got {len(files)}: {', '.join(map(str, files))}); the study "
                              "config is one file, as for `lunarmc --config FILE`")
    path = files[0] if files else Path(default_file)
    cfg = read_yaml(path)
    if cli_config:
        merge_config(cfg, _typed_leaves(dict(cli_config)))
    return validate_config(cfg), path


def data_dir(cfg: Mapping) -> Path:
    env = os.environ.get("LUNARMC_DATA_DIR")
    return Path(env) if env else Path(cfg.get("paths", {}).get("data_dir", "../shared/data"))


def resolve_path(cfg: Mapping, value: str | None) -> Path | None:
    """Expand ``{data_dir}`` in a configured path."""
    if value is None:
        return None
    return Path(str(value).replace("{data_dir}", str(data_dir(cfg))))


def config_hash(cfg: Mapping) -> str:
    """SHA-256 of the canonical JSON of a (validated) config."""
    blob = json.dumps(cfg, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()


def config_json(cfg: Mapping) -> str:
    return json.dumps(cfg, sort_keys=True, default=str)


def get(cfg: Mapping, dotted: str, default: Any = None) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return default
        node = node[part]
    return node


#: Config sections (dotted) read by every mission's models, and by each mission's jobs outside
#: its Monte Carlo error sources (``montecarlo.<mission>``): the descent setup's cache key
#: (:func:`lunarmc.descent.montecarlo.setup_key`) and the Snakemake config groups
#: (``workflow/rules/common.smk``: a job re-runs when its sections change) both use them.
SHARED_SECTIONS = ("study.seed", "paths", "gravity", "forces", "constants", "spacecraft")
MISSION_SECTIONS = {
    "verification": SHARED_SECTIONS + ("propagate",),
    "descent": SHARED_SECTIONS + ("descent", "terrain"),
    "rendezvous": SHARED_SECTIONS + ("rendezvous",),
    "ishigami": SHARED_SECTIONS + ("toy",),
    "linear": SHARED_SECTIONS + ("toy",),
}


def sections(cfg: Mapping, paths: Iterable[str]) -> dict:
    """``{dotted path: value}`` of ``cfg`` at ``paths`` (None where absent)."""
    return {p: get(cfg, p) for p in paths}
