"""The ``ipp`` command: one entry point for everything a user runs, from any folder.

``ipp sweep ...`` is the Hydra app of ``python -m ipp.sweep`` (the same overrides), plus ``--plugins DIR[,DIR2]``
(:mod:`ipp.plugins`: the user's own planners, scenes, fields and priors next to the built-ins); every other
subcommand hands its arguments to ``main(argv)`` of the module that ``python -m`` runs today (the analysis
commands from the installed ``ipp_analysis`` package). ``ipp --help`` imports nothing but this module; a
subcommand's ``--help`` is its module's own. Exit codes pass through: 0 done, 1 failed trials or an internal
error, 2 bad input (nothing ran).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from typing import NamedTuple

EXIT_BAD_INPUT = 2  # as ipp.preflight.EXIT_BAD_INPUT (not imported: `ipp --help` stays light)
PLUGINS_FLAG = "--plugins"


class Command(NamedTuple):
    module: str  # the module whose main(argv) runs the subcommand (``python -m`` runs the same)
    summary: str  # its line in ``ipp --help``


COMMANDS: dict[str, Command] = {
    "sweep": Command("ipp.sweep", "run trials (Hydra overrides; --plugins DIR[,DIR2]: your planners, scenes, ...)"),
    "figures": Command("ipp_analysis.figures", "the paper's figures (Fig. 4-8) of a results folder"),
    "claims": Command("ipp_analysis.claims", "the paper's claims tested on a results folder, every planner paired "
                                             "with every other"),
    "report": Command("ipp_analysis.report", "one-page HTML report of a results folder"),
    "view": Command("ipp_analysis.view", "interactive 3D viewer of one trial (map, path, images)"),
    "ablation": Command("ipp_analysis.ablation", "the ablation table: each difference between the paper and the "
                                                 "authors' code"),
    "beyond": Command("ipp_analysis.beyond", "tables and figures of the fleet and learning experiments"),
    "dispatch": Command("ipp_analysis.dispatch", "do two results folders of one sweep agree (numeric environments)?"),
    "docs-results": Command("ipp_analysis.docs_results", "docs results pages (and the README's Fig. 4 table) from "
                                                         "result folders"),
    "bench": Command("ipp.bench.cli", "benchmarks: quick timings (--full: the scale curve); "
                                      "'ipp bench lowrank' the low-rank map's targets"),
    "bound": Command("ipp.bound", "certified lower bound on Tr(P) after n images from a candidate set "
                                  "-> RESULTS_DIR/_figures/bound.json"),
    "golden": Command("ipp.golden", "golden digest of a small cold-cache sweep: --check FILE or --write FILE"),
}
SUBCOMMANDS = {("bench", "lowrank"): Command("ipp.bench.lowrank", "the low-rank map's targets")}


def usage() -> str:
    """``ipp --help``: one line per subcommand."""
    width = max(map(len, COMMANDS))
    lines = ["usage: ipp COMMAND [ARGS...]   (ipp COMMAND --help: that command's options)", "",
             "Online informative path planning on 3D surfaces (Zhu et al., ICRA 2021): run, analyse, benchmark.",
             "", "commands:"]
    lines += [f"  {name:<{width}}  {command.summary}" for name, command in COMMANDS.items()]
    return "\n".join(lines)


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def split_plugins(arguments: Sequence[str]) -> tuple[list[str], list[str]]:
    """(plug-in folders, the other arguments) of ``ipp sweep``'s command line: every ``--plugins A,B`` or
    ``--plugins=A,B``, anywhere, comma-separated; the rest in order, for Hydra."""
    folders, rest, arguments = [], [], list(arguments)
    while arguments:
        argument = arguments.pop(0)
        if argument == PLUGINS_FLAG:
            if not arguments or arguments[0].startswith("-"):
                raise ValueError(f"{PLUGINS_FLAG} needs a value, expected {PLUGINS_FLAG} DIR[,DIR2]")
            argument = f"{PLUGINS_FLAG}={arguments.pop(0)}"
        if argument.startswith(PLUGINS_FLAG + "="):
            from ipp.plugins import parse

            value = argument.partition("=")[2]
            if not parse(value, ","):
                raise ValueError(f"{argument}: no folder, expected {PLUGINS_FLAG} DIR[,DIR2]")
            folders += parse(value, ",")
        else:
            rest.append(argument)
    return folders, rest


def sweep(arguments: Sequence[str]) -> int:
    """``ipp sweep [--plugins DIR[,DIR2]] OVERRIDES...``: the folders (and those of ``$IPP_PLUGINS``) made
    importable here and in the workers and put on Hydra's search path (:mod:`ipp.plugins`), then
    :func:`ipp.sweep.main` on the remaining arguments exactly as ``python -m ipp.sweep`` takes them."""
    from ipp import plugins

    try:
        folders, rest = split_plugins(arguments)
        active = plugins.activate(folders, origin=PLUGINS_FLAG)
        overrides = plugins.with_searchpath(rest, active)
    except ValueError as error:  # PluginError included: a missing folder, a malformed flag
        return _error(str(error))
    from ipp.sweep import main as sweep_main  # Hydra reads sys.argv itself

    saved = sys.argv
    sys.argv = ["ipp sweep", *overrides]
    try:
        sweep_main()
    finally:
        sys.argv = saved
    return 0


def resolve(name: str, arguments: Sequence[str]) -> tuple[Command, list[str]]:
    """The command that runs ``ipp NAME ARGUMENTS`` and the arguments it gets (a nested subcommand such as
    ``ipp bench lowrank`` consumes its word)."""
    arguments = list(arguments)
    if arguments and (name, arguments[0]) in SUBCOMMANDS:
        return SUBCOMMANDS[name, arguments[0]], arguments[1:]
    return COMMANDS[name], arguments


def run(name: str, arguments: Sequence[str]) -> int:
    """``main(arguments)`` of the module behind ``ipp NAME`` (its return value or ``SystemExit`` code)."""
    command, arguments = resolve(name, arguments)
    try:
        module = importlib.import_module(command.module)
    except ModuleNotFoundError as error:
        if error.name is None or not command.module.startswith(error.name):
            raise  # a missing dependency inside the module: a real error, with its traceback
        print(f"error: ipp {name}: module {command.module} is not installed, expected it with the ipp package "
              f"(pip install . from the repository)", file=sys.stderr)
        return 1
    saved = sys.argv
    sys.argv = [f"ipp {name}", *arguments]  # argparse's default prog and anything reading sys.argv
    try:
        return int(module.main(list(arguments)) or 0)
    finally:
        sys.argv = saved


def main(argv: Sequence[str] | None = None) -> int:
    """``ipp COMMAND [ARGS...]``: see :data:`COMMANDS`."""
    arguments = list(sys.argv[1:] if argv is None else argv)
    if not arguments or arguments[0] in ("-h", "--help", "help"):
        print(usage())
        return 0 if arguments else EXIT_BAD_INPUT
    name, rest = arguments[0], arguments[1:]
    if name not in COMMANDS:
        return _error(f"ipp {name}: unknown command, expected one of {', '.join(COMMANDS)} (ipp --help)")
    if name == "sweep":
        return sweep(rest)
    return run(name, rest)


if __name__ == "__main__":  # python -m ipp.cli
    sys.exit(main())
