"""`jax.distributed.initialize()` for the command lines (`experiments.label`, `experiments.train`).

On a cluster JAX finds the coordinator and the process ids itself (Slurm, Open MPI, Kubernetes,
Cloud TPU); on one host, or anywhere else, all three must be given:

  python -m experiments.label ... --distributed --coordinator localhost:12355 --num-processes 2 --process-id 0
  python -m experiments.label ... --distributed --coordinator localhost:12355 --num-processes 2 --process-id 1
"""

from __future__ import annotations


def check(
    coordinator: str | None, num_processes: int | None, process_id: int | None, distributed: bool = True
) -> str | None:
    """The problem with these settings as a sentence, or None when they are usable.

    distributed: whether --distributed was given (the other three mean nothing without it)."""
    given = [v is not None for v in (coordinator, num_processes, process_id)]
    if any(given) and not distributed:
        return "--coordinator, --num-processes and --process-id need --distributed"
    if any(given) and not all(given):
        return "--coordinator, --num-processes and --process-id go together (give all three, or none on a cluster)"
    if num_processes is not None and num_processes < 1:
        return f"--num-processes must be >= 1, got {num_processes}"
    if process_id is not None and not 0 <= process_id < num_processes:
        return f"--process-id must be in [0, {num_processes}), got {process_id}"
    if coordinator is not None and (":" not in coordinator or not coordinator.rsplit(":", 1)[1].isdigit()):
        return f"--coordinator must be HOST:PORT, got {coordinator!r}"
    return None


def initialize(coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None) -> None:
    """Join the process group (raises ValueError for settings `check` refuses)."""
    problem = check(coordinator, num_processes, process_id)
    if problem:
        raise ValueError(problem)
    import jax

    # CPU processes need a collectives library for the cross-process gradient all-reduce; GPUs use
    # NCCL whatever this says
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
