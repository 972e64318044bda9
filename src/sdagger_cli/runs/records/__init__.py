"""The run record: the one schema of ``iterations.csv`` and ``summary.json``.

:class:`IterationRow` is the only definition of an iterations.csv row. The runner builds one
per iteration (:meth:`IterationRow.build`) and writes them (:func:`write_iterations`), the
report reads them back (:func:`read_iterations`), and the tests build their fixtures from it,
so a column added here appears in all three. Row 0 is pi_0's (or the algorithm's initial
learner's): no aggregation yet, its queries all 0. Row i >= 1 is aggregation round i (its
queries and rollout bookkeeping) and the policy pi_i trained after it (its validation report
and closed-loop evaluation on the train track).

Per-class fields are dicts by class name; in the CSV each becomes one column per class,
``<prefix><class>`` (``queries_LL``, ``val_l2_safe``...). Numbers are rounded on writing to
each field's ``digits``; an undefined value (a class with no samples, a ratio over zero
queries) is written empty and read back as None, as is a column an older file lacks.

This module is also the one schema both files are checked against, by the writer before it
writes and by the reader (the report, ``--resume``) before anything is used: every column's
kind and range (:class:`IterationRow`'s field metadata), every key of summary.json
(:class:`Summary`), and the cross-field rules (:func:`check_rows`, :func:`check_run`): rows
0..N in order, per-class counts that sum to their totals, queries within the budget, a best
iteration that is the run's lowest val_mean_l2, a summary that is its rows' sums, and what the
run's config.yaml says (:class:`RunFacts`). Every violation is one UserInputError line naming
the file and the field.

The package, one module per file it owns: :mod:`.rows` (the row and its rules),
:mod:`.iterations_csv` (iterations.csv), :mod:`.summary` (summary.json and config.yaml),
:mod:`.run` (the rules between one run's files) and :mod:`.checks` (the value kinds they
share, on pydantic, and their one-line errors). Import from ``sdagger_cli.runs.records``.
"""

from sdagger_cli.config.load import (  # noqa: F401 (the report's)
    config_differences,
    flat_config,
    recorded_config,
)
from sdagger_cli.config.schema import SELECTIONS  # noqa: F401 (the report's)
from sdagger_cli.runs.records.checks import (  # noqa: F401
    MAX_COUNT,
    MAX_RECORD_BYTES,
    RecordInvalid,
)
from sdagger_cli.runs.records.iterations_csv import (  # noqa: F401
    read_iterations,
    rows_frame,
    write_iterations,
)
from sdagger_cli.runs.records.row_rules import check_rows  # noqa: F401
from sdagger_cli.runs.records.rows import (  # noqa: F401
    CLASS_LISTS,
    COLUMN_KINDS,
    COLUMNS,
    EXTRA_COLUMN,
    PLAN_PREFIX,
    REQUIRED_COLUMNS,
    TAKEOVER_PREFIX,
    IterationRow,
    columns,
)
from sdagger_cli.runs.records.run import (  # noqa: F401
    FACT_KEYS,
    PER_SEED_KEYS,
    SAME_CONFIG_IGNORES,
    RunFacts,
    check_run,
    run_facts,
)
from sdagger_cli.runs.records.summary import (  # noqa: F401
    STRESS_KEYS,
    TEST_PARTS,
    Summary,
    build_summary,
    check_summary,
    load_summary,
    read_run_config,
    read_summary,
    report_view,
    summary_metrics,
    write_summary,
)
