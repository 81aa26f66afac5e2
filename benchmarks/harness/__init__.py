"""The harness of the studies: the one module a study imports (``from benchmarks import harness``).

Every study of ``benchmarks/`` runs as ``python -m benchmarks.<study>`` from the repository's
root and takes what it shares with the others from here, by job:

* :mod:`~benchmarks.harness.machine`: the machine, its load, the code's commit, torch threads;
* :mod:`~benchmarks.harness.output`: the JSON and plot writers, the results folders, the
  recorded command line, the printed report;
* :mod:`~benchmarks.harness.args`: argument helpers (name lists, seeds, the grid's options);
* :mod:`~benchmarks.harness.agents` and :mod:`~benchmarks.harness.grid`: the one grid runner
  of the learning studies (:class:`GridStudy`: every (task, agent, seed), ``--merge``);
* :mod:`~benchmarks.harness.baseline`, :mod:`~benchmarks.harness.worker` and
  :mod:`~benchmarks.harness.versus`: ``--baseline REV`` installed apart, the worker processes,
  and the one side-by-side runner (:class:`SideBySide`) of the studies that measure this tree
  against another commit;
* :mod:`~benchmarks.harness.flops`: timing, FLOP counting, compiled memory, op profiles, the
  matmul peak;
* :mod:`~benchmarks.harness.settings`: the shared model sizes and the train step either
  version builds; :mod:`~benchmarks.harness.scores`, :mod:`~benchmarks.harness.wm` and
  :mod:`~benchmarks.harness.memory_tasks`: the memory scores, the world model trained alone
  and the memory tasks of known demand it trains on.

Nothing here imports JAX (or torch) at import time, so a study can set ``JAX_PLATFORMS`` and
the like before it imports the harness.
"""

from . import memory_tasks, scores, wm
from .agents import (
    EVAL_SEED_OFFSET,
    AgentSpec,
    build_agent,
    check_plan,
    checkpoints,
    evaluate,
    make_env,
    needs_one_hot,
    ppo_rollout,
    run_agent,
)
from .args import (
    PlanError,
    add_checkpoint_arguments,
    add_mode_flags,
    add_run_arguments,
    chosen_mode,
    comma_list,
    seed_arg,
    select,
)
from .baseline import install_revision, installed_revision, module_file, worker_env
from .flops import (
    compiled_memory,
    cost_flops,
    count_flops,
    matmul_peak,
    op_times,
    timed,
    xla_counts_loop_body_once,
)
from .grid import RUN_FIELDS, GridStudy, load_result, merge_results, run_benchmark, run_grid
from .machine import ROOT, code_version, limit_torch_threads, load_average, machine_info
from .output import (
    RESULTS,
    command_line,
    mean_sd,
    module_command,
    print_report,
    pyplot,
    save_figure,
    study_dir,
    variant_key,
    write_json,
)
from .settings import (
    ENV_ID,
    PAPER_LOSS,
    SIZES,
    compiled_train_step,
    random_batch,
    setting_preset,
    train_step_summary,
    train_step_worker,
    train_steps_side_by_side,
)
from .versus import SideBySide
from .worker import (
    VERSIONS,
    Worker,
    WorkerError,
    compare_versions,
    in_process,
    turn_order,
    worker_main,
)

__all__ = [
    "ENV_ID", "EVAL_SEED_OFFSET", "PAPER_LOSS", "RESULTS", "ROOT", "RUN_FIELDS", "SIZES",
    "VERSIONS", "AgentSpec", "GridStudy", "PlanError", "SideBySide", "Worker", "WorkerError",
    "add_checkpoint_arguments", "add_mode_flags", "add_run_arguments", "build_agent",
    "check_plan", "checkpoints", "chosen_mode", "code_version", "comma_list", "command_line",
    "compare_versions", "compiled_memory", "compiled_train_step", "cost_flops", "count_flops",
    "evaluate", "in_process", "install_revision", "installed_revision", "limit_torch_threads",
    "load_average", "load_result", "machine_info", "make_env", "matmul_peak", "mean_sd",
    "merge_results", "module_command", "module_file", "needs_one_hot", "op_times",
    "ppo_rollout", "print_report", "pyplot", "random_batch", "run_agent", "run_benchmark",
    "memory_tasks", "run_grid", "save_figure", "scores", "seed_arg", "select", "setting_preset",
    "study_dir",
    "timed", "train_step_summary", "train_step_worker", "train_steps_side_by_side",
    "turn_order", "variant_key", "wm", "worker_env", "worker_main", "write_json",
    "xla_counts_loop_body_once",
]  # fmt: skip
