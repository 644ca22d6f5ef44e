"""Label grasps of procedural grippers on objects into resumable shards (issue 3, "CLI and scale").

  python -m experiments.label --grippers 25 --objects 20 --grasps 200 --out data/labels

Grippers: N procedural grippers in the paper's mix, 40% parallel_2f, 40% revolute_2f, 20%
revolute_3f (25 -> 10/10/5; other N by largest remainders), procgrip seeds 0.. in each family,
then the procedural grippers named by `--named` (`{family}_{seed:04d}`, e.g. `--named
revolute_3f_0040 revolute_3f_0041` to add hands of one family beyond the mix; pick seeds that no
validation or test set uses), then the real grippers named by `--real` (e.g. `--grippers 0 --real
franka_panda` for a single-gripper baseline's data), then the hands of the gripper folders named
by `--folders` (your own, e.g. imported with `procgrip.import_urdf` and saved). Every hand must
close in free space (`procgrip.check_closing`) and have its own name, before any labelling.
Objects: `--objects` objects of `--object-source` (default "procedural", indices K..K+M-1 with K =
`--first-object`, default 0); a dataset grows over new objects with another --out and
`--first-object` past the last one labelled, e.g. `--first-object 144 --objects 288`.
Backend: `auto` is MJX on a GPU (batched over all local devices), else the MuJoCo C backend
(`mujoco.rollout`, threaded), which is far faster than MJX on a CPU. Re-running the same command
resumes (finished shards are skipped). The summary is printed and written to <out>/summary.json.

Several processes (`--distributed`, `experiments.distributed` says how to start them) split the
work list round-robin; each writes its own manifest-PPP-of-NNN.json and summary-PPP-of-NNN.json
into the shared --out, and training reads the folder as one. `--merge` then checks that every
process's manifest is there, complete and disjoint, and writes <out>/merged_manifest.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import mjx_label
import procgrip
from experiments import distributed
from experiments.gripper_coverage import family_counts
from mjx_label._src.run import DEFAULT_OBJECTS_PER_SHARD


def procedural_mix(n: int) -> list[tuple[str, int]]:
    """(family, seed) of the N procedural grippers in the 40/40/20 mix, seeds 0.. per family,
    family-major: the order of `make_grippers(n)`."""
    return [(family, seed) for family, k in family_counts(n).items() for seed in range(k)]


def procedural_name(name: str) -> tuple[str, int] | None:
    """(family, seed) of a procedural gripper's name as `procgrip.generate` writes it,
    `{family}_{seed:04d}` ("revolute_3f_0026"); None for any other name."""
    family, _, seed = name.rpartition("_")
    if family in procgrip.family_names() and seed.isdigit() and f"{int(seed):04d}" == seed:
        return family, int(seed)
    return None


def gripper_by_name(name) -> procgrip.Gripper:
    """The gripper a command line names: a procedural `{family}_{seed:04d}` ("revolute_3f_0026"), a
    shipped real gripper ("franka_panda"), or the path of a gripper folder (`Gripper.save`,
    `python -m procgrip --out`: your own hand, e.g. imported with `procgrip.import_urdf`). ValueError
    naming the choices for anything else; a folder that does not load raises its GripperError."""
    name = str(name)
    named = procedural_name(name)
    if named is not None:
        return procgrip.generate(*named)
    if name in procgrip.real_gripper_names():
        return procgrip.real_gripper(name)
    if Path(name, "gripper.json").is_file():
        return procgrip.load(name)
    raise ValueError(
        f"unknown gripper {name!r}: not a procedural {{family}}_{{seed:04d}} with family in "
        f"{list(procgrip.family_names())}, nor a real gripper {list(procgrip.real_gripper_names())}, "
        "nor a gripper folder (one with a gripper.json)"
    )


def hand_identity(gripper) -> dict:
    """What a cache needs besides the name to know the hand: nothing for a procedural or shipped
    name, which pins the hand (and keeps the caches made before this existed); the digest of its
    MJCF and meshes for any other, a gripper folder that may be edited under its name."""
    if procedural_name(gripper.name) is not None or gripper.name in procgrip.real_gripper_names():
        return {}
    from mjx_label._src.shards import gripper_digest

    return {"gripper_sha256": gripper_digest(gripper)}


def make_grippers(n: int) -> list:
    """N procedural grippers in the 40/40/20 mix, seeds 0.. per family, family-major."""
    return [procgrip.generate(family, seed) for family, seed in procedural_mix(n)]


def procedural_grippers(n: int, grow_from: int = 0) -> list:
    """`make_grippers(n)` without the grippers of `make_grippers(grow_from)`, in the same order.

    The 40/40/20 mix of a larger n is not an extension of a smaller one's list (the families are
    interleaved), so growing a 25-gripper dataset to 50 labels these 25 named grippers."""
    have = set(procedural_mix(grow_from))
    return [procgrip.generate(family, seed) for family, seed in procedural_mix(n) if (family, seed) not in have]


def resolve_backend(name: str) -> str:
    """"c" or "mjx" for a --backend value ("auto": MJX on an accelerator, else C)."""
    from mjx_label._src.protocol import resolve_backend as resolve

    return resolve(name)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m experiments.label", description=__doc__.split("\n")[0])
    p.add_argument("--grippers", type=int, default=25, help="procedural grippers, 40/40/20 mix (default 25)")
    p.add_argument("--grow-from", type=int, default=0, metavar="M",
                   help="label only the grippers of the --grippers mix that the M-gripper mix lacks: grows an "
                        "M-gripper dataset to N grippers in another --out (pass another --seed too)")
    p.add_argument("--named", nargs="+", default=[], metavar="NAME",
                   help="procedural grippers by name, {family}_{seed:04d} (e.g. revolute_3f_0040)")
    p.add_argument("--real", nargs="+", default=[], metavar="NAME",
                   help="also label these real grippers (procgrip.real_gripper_names()); --grippers 0 for only them")
    p.add_argument("--folders", nargs="+", default=[], metavar="DIR",
                   help="also label the grippers of these gripper folders (Gripper.save, python -m procgrip "
                        "--out: your own hand); --grippers 0 for only them")
    p.add_argument("--objects", type=int, default=20, help="objects, indices K..K+M-1 of the source (default 20)")
    p.add_argument("--first-object", type=int, default=0, metavar="K",
                   help="index of the first object (default 0): label new objects into another --out")
    p.add_argument("--object-source", default="procedural", help="object source (default procedural)")
    p.add_argument("--grasps", type=int, default=200, help="candidates per (gripper, object) pair (default 200)")
    p.add_argument("--out", default="data/labels", help="output folder (default data/labels)")
    p.add_argument("--backend", choices=("auto", "mjx", "c"), default="auto")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--objects-per-shard", type=int, default=DEFAULT_OBJECTS_PER_SHARD,
                   help=f"objects per shard (default {DEFAULT_OBJECTS_PER_SHARD})")
    p.add_argument("--threads", type=int, default=None, help="C rollout threads (default: all cores)")
    p.add_argument("--batch-size", type=int, default=None,
                   help="MJX grasps per compiled call, split over local devices (default 8192 on GPU, 64 on CPU)")
    p.add_argument("--max-pieces", type=int, default=None,
                   help="MJX template pieces (default: the most any object has)")
    p.add_argument("--sample-workers", type=int, default=None,
                   help="processes sampling candidates ahead of MJX (default: cores - 1 with MJX, 0 with C)")
    p.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() and split the work list over processes")
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="with --distributed off a cluster: process 0's address")
    p.add_argument("--num-processes", type=int, default=None, help="with --distributed off a cluster")
    p.add_argument("--process-id", type=int, default=None, help="with --distributed off a cluster")
    p.add_argument("--merge", action="store_true",
                   help="label nothing: check the per-process manifests in --out and write merged_manifest.json")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    for name in ("objects", "grasps", "objects_per_shard"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.first_object < 0:
        p.error("--first-object must be >= 0")
    if args.grippers < 0 or (args.grippers == 0 and not args.real and not args.named and not args.folders):
        p.error("--grippers must be >= 1, or 0 with --real, --named or --folders")
    not_folders = [d for d in args.folders if not Path(d, "gripper.json").is_file()]
    if not_folders:
        p.error(f"--folders: {not_folders} are not gripper folders (no gripper.json; write one with "
                "Gripper.save or python -m procgrip --out)")
    bad_names = [n for n in args.named if procedural_name(n) is None]
    if bad_names:
        p.error(f"--named: {bad_names} are not procedural gripper names {{family}}_{{seed:04d}} with family in "
                f"{list(procgrip.family_names())}")
    mix = set(procedural_mix(args.grippers))
    twice = sorted({n for n in args.named if procedural_name(n) in mix or args.named.count(n) > 1})
    if twice:
        p.error(f"--named: {twice} would be labelled twice (already in the --grippers mix or named twice)")
    if not 0 <= args.grow_from < args.grippers and args.grow_from:
        p.error(f"--grow-from {args.grow_from} must be below --grippers {args.grippers}")
    problem = distributed.check(args.coordinator, args.num_processes, args.process_id, args.distributed)
    if problem:
        p.error(problem)
    unknown = sorted(set(args.real) - set(procgrip.real_gripper_names()))
    if unknown:
        p.error(f"--real: unknown gripper(s) {unknown}; choose from {list(procgrip.real_gripper_names())}")
    return args


def main(argv=None) -> dict:
    args = parse_args(argv)
    if args.merge:
        try:
            merged = mjx_label.merge_manifests(args.out)
        except (OSError, ValueError) as e:
            raise SystemExit(f"error: --merge: {e}") from None
        print(json.dumps({k: v for k, v in merged.items() if k != "shards"}, indent=1))
        print(f"merged manifest: {args.out}/merged_manifest.json")
        return merged
    if args.distributed:
        distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    try:
        backend = resolve_backend(args.backend)
    except ValueError as e:
        raise SystemExit(f"error: --backend {args.backend}: {e}") from None
    config = {"cli": vars(args), "backend_requested": args.backend, "object_source": args.object_source}
    try:  # a folder that does not load, a hand that does not close, a name given twice: before any work
        grippers = (procedural_grippers(args.grippers, args.grow_from)
                    + [procgrip.generate(*procedural_name(name)) for name in args.named]
                    + [procgrip.real_gripper(name) for name in args.real]
                    + [procgrip.load(folder) for folder in args.folders])
        objects = [mjx_label.load_object(args.object_source, i)
                   for i in range(args.first_object, args.first_object + args.objects)]
        summary = mjx_label.label_run(
            args.out,
            grippers,
            objects,
            grasps_per_pair=args.grasps,
            seed=args.seed,
            backend=backend,
            objects_per_shard=args.objects_per_shard,
            threads=args.threads,
            progress=not args.no_progress,
            config=config,
            batch_size=args.batch_size,
            max_pieces=args.max_pieces,
            sample_workers=args.sample_workers,
            first_object=args.first_object,
        )
    except procgrip.GripperError as e:
        raise SystemExit(f"error: {e}") from None
    brief = {k: v for k, v in summary.items() if k not in ("config", "argv")}
    print(json.dumps(brief, indent=1, default=str))
    print(f"summary: {args.out}/{summary['manifest'].replace('manifest', 'summary')}")
    return summary


if __name__ == "__main__":
    main()
