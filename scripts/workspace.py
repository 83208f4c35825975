"""What the scripts share: running inside the workspace environment (venv + built ros2_ws,
sourced if needed, or the venv alone), the form of their --help, which options a command line
changed, and their output folders and files."""
import argparse
import math
import os
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def reenter(script: str) -> None:
    """Re-execute `script` through scripts/env.sh once; a no-op when already inside it."""
    if "BCI_ENV" in os.environ:
        return
    os.environ["BCI_ENV"] = "1"
    path = pathlib.Path(script).resolve()
    cmd = f'source "{ROOT}/scripts/env.sh" && exec python "{path}" "$@"'
    os.execvp("bash", ["bash", "-c", cmd, path.name, *sys.argv[1:]])


def reenter_venv() -> None:
    """Re-execute the running script with the project's .venv Python, for a script that needs its
    libraries but no ROS environment; a no-op inside the venv, and an error naming setup without one."""
    venv = ROOT / ".venv"
    if pathlib.Path(sys.prefix) == venv:
        return
    if not (venv / "bin" / "python").exists():
        sys.exit(f"{pathlib.Path(sys.argv[0]).name}: error: no {venv}: run `bash scripts/setup.sh` (or `make setup`)")
    os.execv(venv / "bin" / "python", [str(venv / "bin" / "python"), *sys.argv])


def output_folder(p: argparse.ArgumentParser, flag: str, folder) -> pathlib.Path:
    """The folder an option names, made if need be; one that cannot be written is a usage error
    (exit 2) before any work, not a traceback after it."""
    folder = pathlib.Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK):
            raise PermissionError(f"{folder} is not writable")
    except OSError as err:
        p.error(f"{flag}: cannot write {folder}: {err}")
    return folder


def add_overwrite(p: argparse.ArgumentParser) -> None:
    p.add_argument("--overwrite", action="store_true",
                   help="replace files of the names it writes (default: refuse them, as MNE's save methods do)")


def refuse_to_overwrite(p: argparse.ArgumentParser, args: argparse.Namespace, paths) -> None:
    """Files the script would write over: a usage error (exit 2) before any work unless --overwrite,
    since a subject's recordings and decoder take a session to make again."""
    existing = [path for path in map(pathlib.Path, paths) if path.exists()]
    if existing and not args.overwrite:
        more = f" (and {len(existing) - 1} more of the {len(paths)} files it writes)" if len(existing) > 1 else ""
        p.error(f"{existing[0]} exists{more}: --overwrite replaces {'them' if more else 'it'}")


def finite_float(text: str) -> float:
    """An option's number (argparse type=): nan and inf pass every range check (nan <= 0 is
    False), and a run given one stalls rather than stops, so they are refused here."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text} is not a finite number")
    return value


def given(p: argparse.ArgumentParser, args: argparse.Namespace) -> set:
    """The options the command line set to other than their defaults: those a script refuses where
    they would change nothing (one given at its default changes nothing either way)."""
    return {name for name, value in vars(args).items() if value != p.get_default(name)}


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """--help with the docstring as written and each option's default where it has one."""

    def _get_help_string(self, action):
        text = action.help
        unset = action.default is None or action.default is False or action.default in ([], "", argparse.SUPPRESS)
        if not action.option_strings or unset or "default" in text:
            return text
        return f"{text} (default: %(default)s)"  # argparse asks only for an option with a help text
