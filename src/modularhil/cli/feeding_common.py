"""What the feeding commands share (``feeding study | demo | calibrate | train | plate``
in :mod:`modularhil.cli.feeding`, ``feeding run`` and ``serve`` in
:mod:`modularhil.cli.session`): the ``feeding`` command group, the check for the
feeding extra, and loading the offline models and the module calibration."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from modularhil.cli.common import app, fail

feeding_app = typer.Typer(
    help="Robot-assisted bite acquisition on the simulated plate world: the simulated "
    "user study, a step-by-step demo, calibration and training of the offline models.",
    no_args_is_help=True,
)
app.add_typer(feeding_app, name="feeding")


def need_feeding_extra() -> None:
    """Exit with one line when the feeding extra (scipy) is not installed."""
    try:
        import scipy  # noqa: F401
    except ImportError:
        raise fail(
            "the feeding application needs scipy: pip install 'modularhil[feeding]'"
        ) from None


def load_backends(weights: Path | None) -> Any:
    """The four offline models (``--weights``, default: the shipped ones), or one line."""
    from modularhil.feeding.backends.offline import load_offline_backends
    from modularhil.feeding.pipeline import Backends

    if weights is not None and not weights.exists():
        raise fail(f"{weights}: no such weights file")
    what = weights or "the shipped weights"
    try:
        b = load_offline_backends(weights)
    except KeyError as e:
        raise fail(f"{what}: offline model weights without {e}") from None
    except (OSError, ValueError, EOFError) as e:
        # numpy's own message suggests allow_pickle, which is never the answer here
        raise fail(
            f"{what}: not offline model weights (an .npz written by 'modularhil feeding "
            f"train'; {type(e).__name__})"
        ) from None
    return Backends(b.food_type, b.box, b.skill, b.params)


def check_interval_rule(rule: str) -> str:
    """``--interval-rule``'s value, or one line naming the readings."""
    from modularhil.calibration.intervals import RULES

    if rule not in RULES:
        raise fail(f"unknown --interval-rule {rule!r} (choose from {', '.join(RULES)})")
    return rule


def load_confidences(path: Path | None, rule: str | None = None) -> Any:
    """The fitted module calibration (``--calibration``, default: the shipped one),
    read by the interval rule ``rule`` (None: as the file holds it, the paper's)."""
    from modularhil.feeding.confidence import ModuleConfidences

    if rule is not None:
        check_interval_rule(rule)
    try:
        return ModuleConfidences.load(path, rule=rule)
    except (OSError, ValueError, KeyError) as e:
        raise fail(f"{path}: not a feeding calibration file ({e})") from None
