"""Contact sheet of grippers: `python -m procgrip.render --out sheet.png`.

One row per gripper (procedural: families x seeds, then real ones), columns open / half / closed,
the swept-volume boxes drawn in the open and half tiles. Renders with MuJoCo's offscreen renderer
(headless EGL unless MUJOCO_GL says otherwise) and falls back to matplotlib without OpenGL.

  python -m procgrip.render --families parallel_2f revolute_3f --seeds 0:2 --real all --size 256
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # effective only when mujoco is not imported yet

import argparse  # noqa: E402
import sys  # noqa: E402

from procgrip._src import render  # noqa: E402
from procgrip._src.errors import GripperError  # noqa: E402
from procgrip._src.registry import family_names, parse_seeds  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m procgrip.render", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="procgrip_sheet.png", help="PNG to write (default: %(default)s)")
    parser.add_argument(
        "--families", nargs="*", default=list(family_names()), help="procedural families (default: all)"
    )
    parser.add_argument(
        "--seeds", default="0:3", help="seeds: N, A:B (B excluded) or N,M,... (default: %(default)s)"
    )
    parser.add_argument(
        "--real", nargs="*", default=["all"], help="real gripper names, 'all' (default) or nothing for none"
    )
    parser.add_argument("--size", type=int, default=256, help="pixels per square tile (default: %(default)s)")
    parser.add_argument("--no-boxes", action="store_true", help="do not draw the swept-volume boxes")
    parser.add_argument("--backend", choices=("auto", "mujoco", "matplotlib"), default="auto")
    args = parser.parse_args(argv)
    try:
        grippers, notes = render.select_grippers(args.families, parse_seeds(args.seeds), args.real)
        for note in notes:
            print(f"note: {note}", file=sys.stderr)
        result = render.render_sheet(
            grippers, args.out, size=args.size, draw_boxes=not args.no_boxes, backend=args.backend
        )
    except GripperError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"backend: {result.backend}")
    print(
        f"wrote {result.path} ({result.width}x{result.height} px, {result.n_grippers} grippers, "
        f"tiles {args.size} px)"
    )
    print(f"wall time {result.wall_s:.2f} s (rendering {result.render_s:.2f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
