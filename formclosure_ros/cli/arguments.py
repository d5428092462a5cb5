"""The command lines' shared argument handling: one flag per plan option, errors as one line."""

from __future__ import annotations

import argparse
import os
import sys

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import Option


#: What a process killed by SIGPIPE returns to the shell (128 + 13): the reader of our output went away.
EXIT_BROKEN_PIPE = 141


def broken_pipe() -> int:
    """After a BrokenPipeError (the reader left, ``| head``): nothing more is written to the closed pipe
    at exit, and no traceback; returns :data:`EXIT_BROKEN_PIPE`."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return EXIT_BROKEN_PIPE


class UsageError(Exception):
    """A command-line error found by argparse (reported like InvalidInputError)."""


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage) and do not exit."""

    def error(self, message):
        raise UsageError(message)


# -- argument types: argparse turns ArgumentTypeError into "argument --x: <message>" ----------------------
def point_argument(text: str) -> tuple[float, float, float]:
    """``X,Y,Z`` as three floats."""
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers separated by commas), got {text!r}")
    return values


def option_type(opt: Option):
    """The argparse ``type`` of an option: text to value, checked by the option itself."""
    def parse(text: str):
        if opt.type is int:
            try:
                value = int(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        elif opt.type is float:
            try:
                value = text if (opt.auto and text == "auto") else float(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        else:
            value = text
        try:
            return opt.check(value)
        except InvalidInputError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = opt.name  # argparse names the type in some messages
    return parse


def add_option(p: argparse.ArgumentParser, opt: Option) -> None:
    """One flag (and its aliases) per plan option; unset flags stay unset, so presets can apply."""
    shown = "auto" if opt.auto and opt.default == 0 else opt.default
    unit = f" ({opt.unit})" if opt.unit else ""
    help_text = f"{opt.doc} Allowed: {opt.range_text()}{unit}. Default: {shown}."
    help_text = help_text.replace("%", "%%")
    if opt.type is bool:
        p.add_argument(*opt.flags, dest=opt.name, action=argparse.BooleanOptionalAction,
                       default=argparse.SUPPRESS, help=help_text)
    else:
        metavar = "{" + ",".join(opt.choices) + "}" if opt.choices else {int: "N", float: "X"}[opt.type]
        p.add_argument(*opt.flags, dest=opt.name, type=option_type(opt), metavar=metavar,
                       default=argparse.SUPPRESS, help=help_text)


def add_hand_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of a hand: ``--hand URDF --fingertip-links L1 L2 ... [--fingertip-offset X Y Z]
    [--palm-link L]`` (the fingertip spheres' radius is the plan option ``--fingertip-radius``)."""
    hand = p.add_argument_group("a hand (plan grasps it can take: wrist pose and joint positions)")
    hand.add_argument("--hand", metavar="URDF",
                      help="the hand's URDF file (its collision geometry is checked)")
    hand.add_argument("--fingertip-links", metavar="LINK", nargs="+",
                      help="one link per finger, in finger order (with --hand)")
    hand.add_argument("--fingertip-offset", metavar=("X", "Y", "Z"), type=float, nargs=3,
                      help="the fingertip sphere's centre in each fingertip link's frame "
                      "(default its origin)")
    hand.add_argument("--palm-link", metavar="LINK",
                      help="the link the hand approaches with (default the URDF's root link)")


def command_line_hand(args: argparse.Namespace, radius: float):
    """The :class:`~formclosure_ros.hand.model.HandModel` of the hand flags (None without ``--hand``)."""
    if args.hand is None:
        if args.fingertip_links or args.fingertip_offset or args.palm_link:
            raise InvalidInputError("--fingertip-links, --fingertip-offset and --palm-link need --hand URDF")
        return None
    if not args.fingertip_links:
        raise InvalidInputError("--hand needs --fingertip-links: one link per finger, in finger order")
    from formclosure_ros.hand.model import HandModel   # imports Pinocchio: only with a hand
    return HandModel.load(args.hand, args.fingertip_links, fingertip_radius=radius,
                          fingertip_offset=args.fingertip_offset or (0.0, 0.0, 0.0), palm_link=args.palm_link,
                          package_dirs=[os.path.dirname(os.path.abspath(args.hand))])
