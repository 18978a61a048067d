"""The ``radarviz`` command line: one entry point, one module per subcommand.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; only the chosen one is imported (torch is slow to import).
Bad input anywhere (a ``core.errors.DataError``), and a file system refusal (an ``OSError``: read-only, full,
missing), ends with one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from core.cli import os_error_line
from core.errors import DataError

# PyTorch's CPU threads (GNU OpenMP) spin at every barrier by default; where the cores are shared (the
# app's drawing thread, a browser, other jobs) a spinning thread holds the core its peer needs: a
# 2-thread forward pass of the demo model ran 3x slower (docs/evaluation.md). Set before torch loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("radarviz.commands.serve", "open the browser app on a session"),
    "train": ("core.train", "train NVRadarNet (also under torchrun)"),
    "eval": ("core.evaluate", "evaluate a checkpoint and write a report folder"),
    "review": ("radarviz.commands.review", "rank the labels worth a look (review queue) as JSON"),
    "sweep": ("radarviz.commands.sweep", "evaluate a checkpoint over a list of values of one parameter"),
    "export": ("core.export", "export a checkpoint to ONNX and INT8"),
    "bench": ("radarviz.commands.bench", "benchmarks: sim, preprocess, model, ingest, app (none: one frame end to end)"),
    "import": ("radarviz.commands.importer", "create a session from a nuScenes folder or a ROS bag"),
    "inspect-bag": ("radarviz.commands.inspect_bag", "list a bag's topics and propose a mapping"),
    "export-labels": ("radarviz.commands.export_labels", "write a session's corrected labels"),
    "export-demo": ("radarviz.commands.export_demo", "record a session's frames as a demo for a static web server"),
    "export-foxglove": ("radarviz.commands.export_foxglove", "write a session's frames as an MCAP file for Foxglove"),
    "session": ("radarviz.commands.session", "create or copy a session folder"),
    "world-stats": ("radarviz.commands.world_stats", "radar statistics of synthetic drives (RCS, clutter, ghosts, cutoffs)"),
    "ablate": ("radarviz.commands.ablate", "train and evaluate variants of the paper's design choices over seeds"),
}


def _top_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="radarviz",
        description="NVRadarNet radar perception: app, training, evaluation, export, benchmarks.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="commands:\n" + "\n".join(f"  {k:<14} {v[1]}" for k, v in COMMANDS.items())
        + "\n\n'radarviz COMMAND --help' for each.",
    )
    p.add_argument("command", nargs="?", help="one of the commands below")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        _top_parser().print_help()
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"radarviz: error: unknown command {name!r} (one of: {', '.join(COMMANDS)})", file=sys.stderr)
        return 2
    module_name, help_text = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"radarviz {name}", description=help_text)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    try:
        return int(module.run(args) or 0)
    except DataError as e:
        print(f"radarviz {name}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a file system refusal no reader turned into a DataError: still one line
        print(f"radarviz {name}: error: {os_error_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
