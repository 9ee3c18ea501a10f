"""Options several commands share, spelled once."""

from __future__ import annotations

import argparse
import shlex
import sys

from controllers.registry import NAMES as CONTROLLER_NAMES
from controllers.registry import PAPER_CONTROLLERS, RUNNABLE
from twin.core import disturbance_file, params
from twin.core.errors import UserError
from twin.plants.plant_registry import PLANT_KINDS
from twin.sim import scenarios

#: What ``compare`` runs by default: the paper family's controllers that run with their defaults.
CONTROLLER_CHOICES = PAPER_CONTROLLERS
#: ``--controller`` choices where no policy can be loaded (``sweep``): every controller that runs with its
#: defaults, the thesis family's included.
RUNNABLE_CHOICES = RUNNABLE
#: What --controller takes in run, compare and fly: the registered laws or a learned policy (--policy names it).
WITH_POLICY = CONTROLLER_NAMES


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose refusals are one line on stderr and exit status 2, like every other
    bad input (argparse's own puts the usage first; ``--help`` still shows it)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help').\n")


def seed(text: str) -> int:
    """An argparse type: a seed is a whole number from 0 (numpy's generators take no negative one)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a seed is a whole number from 0 up, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed is a whole number from 0 up, got {value}")
    return value


def add_scenario(p: argparse.ArgumentParser, default: str | None = "case1") -> None:
    p.add_argument("--scenario", default=default, metavar="NAME|FILE",
                   help=f"built-in ({', '.join(scenarios.BUILTIN)}) or a scenario TOML file (default: %(default)s)")


def add_disturbance_file(p: argparse.ArgumentParser) -> None:
    """``--disturbance FILE``: a disturbance file's payload and friction entries, added to the stand."""
    p.add_argument("--disturbance", default=None, metavar="FILE",
                   help="a TOML file of [[disturbance]] entries added to the stand: kind = 'payload' (mass_kg, "
                        "position_m = [x, y, z] in the beam's frame, at_s) or 'friction' (axis, coulomb_N_m, "
                        "viscous_N_m_s, at_s); the MuJoCo plant models them (docs/disturbances.md)")


def load_scenario(args):
    """The scenario of ``--scenario`` with the entries of ``--disturbance`` (if the command has it) added."""
    sc = scenarios.load(args.scenario)
    path = getattr(args, "disturbance", None)
    return sc if path is None else scenarios.with_added_disturbances(sc, disturbance_file.load(path))


def add_plant(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", default="mujoco", choices=PLANT_KINDS,
                   help="the MuJoCo twin or the paper's analytic model (default: %(default)s)")
    p.add_argument("--params", default=None, metavar="NAME|FILE",
                   help=f"the plant's true parameters: {', '.join(params.BUILTIN)} or a TOML file "
                        "(default: the scenario's)")
    p.add_argument("--controller-params", default=None, metavar="NAME|FILE",
                   help="the parameters the controllers believe: paper (Table 1), estimated (Table 2) or a file "
                        "(default: the scenario's)")


def add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds of simulated time (default: the scenario's, 60 s for the paper's cases)")
    p.add_argument("--seed", type=seed, default=None, metavar="N", help="seed of the sensor noise (default: the scenario's)")
    p.add_argument("--realistic-sensors", action="store_true",
                   help="encoder quantization (2048/4096 counts per rev) and rates from differentiated encoder angles")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--no-log", action="store_true", help="do not write the MCAP log of the run")
    add_engine_option(p)


def add_engine_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", default="auto", choices=("auto", "compiled", "python"),
                   help="who runs the loop's steps: the compiled loop (C against MuJoCo's C API; the same numbers "
                        "bit for bit, several times faster), the Python loop, or auto: compiled where it can run "
                        "the plant, controller and reference, else Python (default: %(default)s)")


def command_line() -> str:
    """The command line as typed, for the log's metadata."""
    return "aero-twin " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def add_video_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--video", action="store_true",
                   help=f"also replay {what} offscreen as H.264 MP4 (640x480, 30 fps, tracking camera, reference "
                        "ghost); needs EGL or OSMesa (scripts/setup installs them)")


def add_policy_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", default=None, metavar="MODULE:FUNCTION",
                   help="with --controller policy: a callable obs -> action in [-1, 1]^2, e.g. mymod:act (a module "
                        "importable from here) or path/to/file.py:act; the observation is the Gymnasium "
                        "environment's (docs/gym.md)")
    p.add_argument("--policy-rate", type=float, default=None, metavar="HZ",
                   help="how often the policy is evaluated, its action held in between (default: the callable's "
                        "control_rate_hz attribute, else every control period)")


def check_policy(controllers, args) -> None:
    """--policy goes with the policy controller, and the policy controller with --policy."""
    wants = "policy" in controllers
    if wants and not args.policy:
        raise UserError("--controller policy needs --policy MODULE:FUNCTION (e.g. --policy mymod:act).")
    if args.policy and not wants:
        raise UserError(f"--policy {args.policy} is for --controller policy (the controller is "
                        f"{', '.join(controllers)}).")
