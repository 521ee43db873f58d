"""Running an optimisation: the run and its evaluators (runner), its report (report), the
multi-seed study (study), the benchmark (bench) and the in-process command line (cli)."""

from .report import (
    best_evaluation,
    plot_convergence,
    plot_workspace,
    result_dict,
    write_report,
    write_report_files,
)
from .runner import (
    DEFAULT_GENERATIONS,
    DEFAULT_MODE,
    EvalRecord,
    GenerationRecord,
    LocalEvaluator,
    Run,
    Settings,
    evaluate_design,
    run_local,
    warm_up,
)

__all__ = [
    "DEFAULT_GENERATIONS",
    "DEFAULT_MODE",
    "EvalRecord",
    "GenerationRecord",
    "LocalEvaluator",
    "Run",
    "Settings",
    "best_evaluation",
    "evaluate_design",
    "plot_convergence",
    "plot_workspace",
    "result_dict",
    "run_local",
    "warm_up",
    "write_report",
    "write_report_files",
]
