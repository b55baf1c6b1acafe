"""Writes ``docs/schema.md``, the output schema, from the code's own lists (run by
``conf.py`` on every build, so the page cannot drift from the code): every metric of
:data:`wncs_mj.loop.metrics.METRIC_KEYS` with its description, the ``--per-sim`` columns,
the columns of ``wncs reproduce``'s tables (:mod:`wncs_apps.eval.experiments.columns`), and
the keys of the JSON and manifest files with their ``schema_version``."""

from __future__ import annotations

from pathlib import Path


def write(path: Path) -> None:
    from wncs_apps.eval.evaluate import PER_SIM_COLUMNS
    from wncs_apps.eval.experiments.columns import COLUMN_DESCRIPTIONS, SUFFIX_RULES
    from wncs_mj import OUTPUT_SCHEMA_VERSION
    from wncs_mj.loop.metrics import metric_descriptions
    from wncs_mj.recording.reader import SERIES_COLUMNS

    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    lines = [
        "# Output schema",
        "",
        f"Every JSON, manifest, result file and per-simulation table the commands write carries "
        f"`schema_version` (now {OUTPUT_SCHEMA_VERSION}). Each reads into pandas with no arguments "
        "(`pandas.read_csv(FILE)`, `pandas.read_parquet(FILE)`, `pandas.read_json(FILE)` for `wncs evaluate`'s "
        "JSON, single- or multi-loop; tested). The run's bookkeeping files (`manifest.json`, `<name>.result.json`) "
        "are nested documents: `json.load`, or `pandas.json_normalize` on what it returns. "
        "This page is generated from the code on every build of the site.",
        "",
        "## Metrics",
        "",
        "The per-method metrics of `wncs evaluate` (its table, `--json`'s `methods`), of each loop of "
        "`--loops`, of the sweep's `results.csv` and of the experiments' runs. Each is computed per "
        "simulation and averaged over the simulations unless it says otherwise "
        "(`wncs_mj.loop.metrics`).",
        "",
        "| metric | meaning and unit |",
        "|---|---|",
        *[f"| `{k}` | {cell(v)} |" for k, v in metric_descriptions().items()],
        "",
        "## `wncs evaluate --per-sim FILE.csv` (or `FILE.parquet`)",
        "",
        "One row per simulation and method (with `--loops`: per loop, with its `plant` and `method`): "
        "`schema_version`, `method` (or `loop`, `plant`, `method`), `sim` (0-based), then "
        + ", ".join(f"`{c}`" for c in PER_SIM_COLUMNS)
        + " (costs as the metrics of the same names, per simulation; `sc_count` transmissions, "
        "`steps_run` steps before it diverged or T, `sc_rate` transmissions per step run, "
        "`sc_energy_j` battery energy spent on transmissions in J, `diverged` 0 or 1).",
        "",
        "## `wncs reproduce` tables",
        "",
        "Each experiment writes its main table as `<name>.csv` and each other table as "
        "`<name>_<table>.csv`, tidy: one row per setting, the setting a column (`delta`, `setting`, "
        "`snr_db`, ...) rather than part of a column's name. A column named like a metric above "
        "(`total_cost`, `bounded_fraction`, ...) is that metric of the row's run, per method and "
        "averaged over its simulations (in `nonaffine_map` then averaged over the cell's seeds; in "
        "`shared_channel` and `medium_access` over the K loops as well). The other columns "
        "(`wncs_apps.eval.experiments.columns`; (-): dimensionless):",
        "",
        "| column | meaning and unit |",
        "|---|---|",
        *[f"| `{k}` | {cell(v)} |" for k, v in sorted(COLUMN_DESCRIPTIONS.items())],
        "",
        "A column `<column><suffix>` not listed is a statistic of the listed column or metric `<column>`:",
        "",
        *[f"- `{suffix}`: {cell(meaning)}" for suffix, meaning in SUFFIX_RULES],
        "",
        "## `wncs replay FILE.rrd --to-csv OUT.csv`",
        "",
        "Every scalar series of a recording (rerun's own reader, "
        "`wncs_mj.recording.reader.series_table`), one row per series and step: "
        + ", ".join(f"`{c}`" for c in SERIES_COLUMNS)
        + " (`method` and `sim` where the series lies under `/<method>/sim_<k>`, `series` the rest of its "
        "path, `sim_time` in s).",
        "",
        "## JSON and manifest files",
        "",
        "| file | keys |",
        "|---|---|",
        "| `wncs evaluate --json` | `schema_version`, `config` (every `EvaluationConfig` field, `dt`, the plant's "
        "identity, the link constants, `plugin_identity`), `methods` (method -> metric -> value; NaN as null) |",
        "| `wncs evaluate --loops ... --json` | `schema_version`, `config`, `loops` (keyed by the loop's index in "
        "`--loops`, `\"0\"`, `\"1\"`, ...: plant, method, metrics, medium_access), `aggregate` |",
        "| `wncs sweep`'s `manifest.json` | `schema_version`, `grid`, `seeds`, `block_sims`, `points`, `plants`, "
        "`checkpoints`, `plugin_identity`, `code` |",
        "| `wncs reproduce`'s `<name>.result.json` | `schema_version`, `name`, `title`, `config`, `tables`, "
        "`files`, `summary`, `verdicts`, `notes`, `elapsed_s`, `format` |",
        "",
    ]
    text = "\n".join(lines)
    if not path.is_file() or path.read_text() != text:
        path.write_text(text)
