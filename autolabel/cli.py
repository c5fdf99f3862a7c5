"""The `autolabel` command line. Each subcommand lives in `autolabel/commands/<name>.py` and
exposes `add_arguments(parser)` and `run(args) -> int`; modules import lazily so that
`autolabel eval` does not pay for torch."""

from __future__ import annotations

import argparse
import importlib
import keyword
import sys

from autolabel.console import configure_logging

# name -> one-line help. The module autolabel.commands.<name> implements it (a Python keyword
# such as `import` gets a trailing underscore: autolabel/commands/import_.py).
COMMANDS: dict[str, str] = {
    "serve": "run the service: embedded PostgreSQL, migrations, REST API and worker processes",
    "worker": "run one labeling worker against the service database (scale-out)",
    "submit": "upload a scene log to the service; --wait follows the job to its GeoJSON",
    "eval": "Chamfer AP of predictions against ground truth (MapTR result format)",
    "trace": "trace one mask image (Potrace or OpenCV) and apply a class's vectorization rule",
    "datagen": "simulate drives through maps and cache training samples (BEV + GT masks)",
    "train": "train the segmentation model on a training-sample cache (checkpoints, resume, validation)",
    "label": "label one scene log (MCAP) into a fused vector map, GeoJSON and a Rerun recording",
    "simulate": "simulate drives through a map into MCAP scene logs (LiDAR, poses, GT map)",
    "demo": "the main job: simulate a scene, label it through the embedded service, export it",
    "import": "convert a real dataset log (Argoverse 2) into an MCAP scene log",
    "calibrate": "refit a checkpoint's confidence calibrator on simulated drives with GT",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="autolabel", description=__doc__.split("\n")[0])
    parser.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="debug logging, libraries' routine lines included (autolabel/console.py)",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help_text in COMMANDS.items():
        mod_name = name.replace("-", "_") + ("_" if keyword.iskeyword(name) else "")
        module = importlib.import_module(f"autolabel.commands.{mod_name}")
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


class UserError(Exception):
    """An error to report to the user in one line, without a traceback."""


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(verbose=args.verbose)
    try:
        return int(args._module.run(args) or 0)
    except (UserError, ValueError, FileNotFoundError) as exc:
        print(f"autolabel {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    # Run the package's module, not this __main__ copy: commands raise autolabel.cli.UserError,
    # which is a different class from the one `python -m autolabel.cli` would define here.
    from autolabel.cli import main as _main

    sys.exit(_main())
