"""Seeds as a study's axis: a study config's seed count, set from its [study] table or `--seeds N`, and the
replicate runs of its control configuration.

    [study]
    seeds = 3                # every run of the top [grid] at seeds 0..N-1 (`--seeds N` overrides)
    replicates = 2           # extra seeds N..N+R-1 of the control: lambda_e = 0 of `replicate_group`
    replicate_group = "main" # the group whose settings the replicates copy (default: the first group)

A group that lists its own seeds keeps them (a one-seed extended grid stays one seed). The replicates form
a group "replicates" with the copied group's settings and grid at lambda_e = 0: runs alike but for the
seed, so the report can say how far apart two identical configurations land (the noise floor).

`seeded_config` writes the expanded config (plain TOML, what the sweep reads and keeps as sweep.toml) and
returns its path; a config without either key and no `--seeds` is returned as it is.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write, read_text

REPLICATE_GROUP = "replicates"
CONTROL_LAMBDA = 0.0
KEYS = ("seeds", "replicates", "replicate_group")


def seed_settings(study: dict[str, Any], source: Path | str) -> tuple[int | None, int, str | None]:
    """(seeds, replicates, replicate_group) of a [study] table, each checked."""
    seeds, replicates, group = study.get("seeds"), study.get("replicates", 0), study.get("replicate_group")
    if seeds is not None and not _count(seeds, 1):
        raise ConfigError(f"{source}: study.seeds: must be an integer >= 1 (got {seeds!r})")
    if not _count(replicates, 0):
        raise ConfigError(f"{source}: study.replicates: must be an integer >= 0 (got {replicates!r})")
    if group is not None and not isinstance(group, str):
        raise ConfigError(f"{source}: study.replicate_group: must be a group name (got {group!r})")
    return seeds, replicates, group


def expand(data: dict[str, Any], source: Path | str, seeds: int | None = None) -> dict[str, Any]:
    """The config table with its seed axis set (module docstring); `seeds` overrides study.seeds."""
    study = dict(data.get("study", {}))
    declared, replicates, group_name = seed_settings(study, source)
    count = seeds if seeds is not None else declared
    if count is None and not replicates:
        return data
    out = {k: v for k, v in data.items()}
    grid = dict(out.get("grid", {}))
    if count is None:
        listed = grid.get("seed", [0])
        count = len(listed) if isinstance(listed, list) else 1
    grid["seed"] = list(range(count))
    out["grid"] = grid
    groups = [dict(g) for g in out.get("group", [])] or [{"name": "main"}]
    if any(g.get("name") == REPLICATE_GROUP for g in groups):
        raise ConfigError(f"{source}: group {REPLICATE_GROUP!r}: the name is the study's replicates'")
    if replicates:
        names = [g.get("name") for g in groups]
        chosen = group_name or names[0]
        if chosen not in names:
            raise ConfigError(
                f"{source}: study.replicate_group: no group {chosen!r}; groups: {', '.join(map(str, names))}"
            )
        copied = groups[names.index(chosen)]
        replicate = {
            "name": REPLICATE_GROUP,
            "train": dict(copied.get("train", {})),
            "grid": {
                **copied.get("grid", {}),
                "lambda_e": [CONTROL_LAMBDA],
                "seed": list(range(count, count + replicates)),
            },
        }
        groups.append(replicate)
    out["group"] = groups
    out["study"] = {**study, "seeds": count, "replicates": replicates}
    return out


def seeded_config(config: Path, seeds: int | None, folder: Path) -> Path:
    """`config` with its seed axis set, written as `folder`/study.toml (resumable: the same config and seeds
    write the same file); `config` itself where there is nothing to set. A folder whose study.toml says
    something else (another config, another --seeds) is refused in one line, the file left as it was: the
    sweep in it was planned from that file."""
    text = read_text(config)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{config}: not valid TOML ({e})") from None
    expanded = expand(data, config, seeds)
    if expanded is data:
        return config
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "study.toml"
    head = (
        f"# {config.name} with its seed axis set: seeds 0..{expanded['study']['seeds'] - 1} of every run, "
        f"{expanded['study']['replicates']} replicate seed(s) of the control (lambda_e = 0). Written by the "
        "study command; the source config's comments explain the design.\n"
    )
    text = head + tomli_w.dumps(expanded)
    if path.exists() and read_text(path) != text:
        raise ConfigError(
            f"{path}: this folder's study was set up from another config or seed count (study.seeds "
            f"{_written_seeds(path)}, now {expanded['study']['seeds']}); resume it with the settings it was "
            "started with, or give another --out"
        )
    atomic_write(path, text)
    return path


def _written_seeds(path: Path) -> Any:
    try:
        return tomllib.loads(read_text(path)).get("study", {}).get("seeds", "?")
    except tomllib.TOMLDecodeError:
        return "unreadable"


def _count(value: Any, minimum: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= minimum
