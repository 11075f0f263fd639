"""One source of truth per FMU: ``variables.toml`` -> C header, C table, modelDescription.xml, .fmu.

Run from the checkout's root as ``python -m models_src.tools.fmugen COMMAND ...``:

    generate MODEL_DIR OUT_DIR [--salt TEXT]   write variables.h, variable_table.inc,
                                               modelDescription.xml into OUT_DIR
    sources MODEL_DIR                          print the C sources (';'-separated, for CMake)
    versions MODEL_DIR                         print the FMI versions the model is built for ("2;3")
    pack MODEL_DIR OUT_DIR LIBRARY FMU_PATH [--extra-binary PLATFORM=PATH ...]
                                               zip modelDescription.xml, the linux64 binary,
                                               other platforms' binaries and sources/
    generate3 | sources3 | pack3 ...           the same for the FMI 3.0 FMU (see fmi3.py); with
                                               --scheduled, the FMI 3.0 Scheduled Execution FMU
                                               of a model with clocks
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from . import spec
from .pack import FMI3_PLATFORM, generate, generate3, pack, pack3


def _platform_binary(text: str) -> tuple[str, Path]:
    folder, sep, path = text.partition("=")
    if not sep or not folder or not path or "/" in folder or folder == "linux64":
        raise argparse.ArgumentTypeError(f"{text!r}: want PLATFORM=PATH with a platform folder other than linux64")
    if not Path(path).is_file():
        raise argparse.ArgumentTypeError(f"{text!r}: {path} is not a file")
    return folder, Path(path)


def add_fmi3_commands(sub) -> None:
    g = sub.add_parser("generate3", help="the FMI 3.0 build's generated files")
    g.add_argument("model_dir", type=Path)
    g.add_argument("out_dir", type=Path)
    g.add_argument("--salt", default="")
    s = sub.add_parser("sources3", help="the FMI 3.0 build's C sources and headers (';'-separated)")
    s.add_argument("model_dir", type=Path)
    p = sub.add_parser("pack3", help="zip the FMI 3.0 .fmu")
    for name in ("model_dir", "gen_dir", "library", "fmu_path"):
        p.add_argument(name, type=Path)
    p.add_argument("--platform", default=FMI3_PLATFORM, help="FMI 3.0 platform tuple of the binary")
    p.add_argument(
        "--extra-binary",
        action="append",
        default=[],
        type=_fmi3_platform_binary,
        metavar="PLATFORM=PATH",
        help="another platform's library, e.g. x86_64-windows=build/platforms/fmi3/x86_64-windows/"
        "Model.dll (repeatable)",
    )
    for command in (g, s, p):
        command.add_argument("--scheduled", action="store_true", help="the Scheduled Execution FMU (needs clocks)")


def _fmi3_platform_binary(text: str) -> tuple[str, Path]:
    folder, sep, path = text.partition("=")
    if not sep or not re.fullmatch(r"[a-z0-9_]+-[a-z0-9]+", folder):
        raise argparse.ArgumentTypeError(f"{text!r}: want PLATFORM=PATH with an FMI 3.0 platform tuple <arch>-<system>")
    if not Path(path).is_file():
        raise argparse.ArgumentTypeError(f"{text!r}: {path} is not a file")
    return folder, Path(path)


def _print_files(files: list[Path]) -> None:
    """The files as CMake reads a list: ';'-separated, no newline."""
    print(";".join(p.as_posix() for p in files), end="")


def run_fmi3_command(args) -> bool:
    """Run an FMI 3.0 command; False if args.cmd is none of them."""
    if args.cmd == "generate3":
        generate3(args.model_dir, args.out_dir, args.salt, args.scheduled)
    elif args.cmd == "sources3":
        model = spec.load_scheduled_model(args.model_dir) if args.scheduled else spec.load_model_for(args.model_dir, 3)
        _print_files(spec.fmi3_source_files(model) + spec.fmi3_header_files(model, args.scheduled))
    elif args.cmd == "pack3":
        extra = dict(args.extra_binary)
        if args.platform in extra:
            raise spec.SpecError(f"pack3: --extra-binary names {args.platform}, the platform of the main library")
        pack3(args.model_dir, args.gen_dir, args.library, args.fmu_path, args.platform, extra, args.scheduled)
    else:
        return False
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m models_src.tools.fmugen",
        description=f"{__doc__}\nThe variables.toml format (spec.py):\n\n{spec.__doc__}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate")
    g.add_argument("model_dir", type=Path)
    g.add_argument("out_dir", type=Path)
    g.add_argument("--salt", default="", help="build flags, so that another build kind gets another GUID")
    s = sub.add_parser("sources")
    s.add_argument("model_dir", type=Path)
    sub.add_parser("versions").add_argument("model_dir", type=Path)
    p = sub.add_parser("pack")
    for name in ("model_dir", "gen_dir", "library", "fmu_path"):
        p.add_argument(name, type=Path)
    p.add_argument(
        "--extra-binary",
        action="append",
        default=[],
        type=_platform_binary,
        metavar="PLATFORM=PATH",
        help="another platform's library, e.g. win64=build/platforms/win64/Model.dll (repeatable)",
    )
    add_fmi3_commands(sub)
    args = ap.parse_args(argv)
    try:
        if run_fmi3_command(args):
            pass
        elif args.cmd == "generate":
            generate(args.model_dir, args.out_dir, args.salt)
        elif args.cmd == "sources":
            model = spec.load_model_for(args.model_dir, 2)
            _print_files(spec.source_files(model) + spec.header_files(model))
        elif args.cmd == "versions":
            print(";".join(str(v) for v in spec.load_model(args.model_dir).fmi_versions), end="")
        else:
            pack(args.model_dir, args.gen_dir, args.library, args.fmu_path, dict(args.extra_binary))
    except spec.SpecError as exc:
        print(f"fmugen: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
