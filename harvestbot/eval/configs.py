"""The two configurations of the evaluation, run in the same simulator on the same scenes."""

from __future__ import annotations

from dataclasses import dataclass, replace

from harvestbot.control.area import HarvestSettings
from harvestbot.core.errors import ConfigurationError


@dataclass(frozen=True, slots=True)
class EvalConfig:
    """What the controller and the vision do differently in one configuration.

    ``settings`` are the controller's knobs (order method, separation rule, re-perception between
    picks); ``segmentation`` and ``threshold_mode`` select the vision pipeline's variants. The
    number of arms is set per trial (Table 2 runs with both arms, Table 4 with one and with two).
    """

    name: str
    description: str
    settings: HarvestSettings
    segmentation: str
    threshold_mode: str

    def with_arms(self, arms: int) -> HarvestSettings:
        """The controller settings with ``arms`` arms."""
        return replace(self.settings, arms=arms)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready description."""
        s = self.settings
        return {
            "name": self.name,
            "description": self.description,
            "order": s.order,
            "separation_rule": s.separation_rule,
            "reperceive_each_pick": s.reperceive_each_pick,
            "sweep_after_pass": s.sweep_after_pass,
            "scan_to_target": s.scan_to_target,
            "plan_reservations": s.plan_reservations,
            "follow_up_without_waiting": s.follow_up_without_waiting,
            "segmentation": self.segmentation,
            "threshold_mode": self.threshold_mode,
        }


PAPER = EvalConfig(
    name="paper",
    description=(
        "the paper's robot: adaptive colour thresholds and its segmentation (section 5), its "
        "order rules (section 6.3), its separation rule (section 8), open-loop picking of an "
        "image area from one frame (section 11.2), a second frame only for second attempts"
    ),
    settings=HarvestSettings(2, "paper", "paper", False),
    segmentation="paper",
    threshold_mode="adaptive",
)

HARVESTBOT = EvalConfig(
    name="harvestbot",
    description=(
        "every improvement: improved segmentation (hole filling, touching berries split, shape "
        "rejection, one-sided S/V window), the optimal two-arm order (makespan search), the "
        "improved separation rule (also pushing aside what hangs under the target), a fresh "
        "frame before every pick, rail reservations of the planned paths, and an arm's "
        "follow-up of its own failures without waiting for the other arm"
    ),
    settings=HarvestSettings(
        2,
        "optimal",
        "improved",
        reperceive_each_pick=True,
        sweep_after_pass=True,
        scan_to_target=True,
        plan_reservations=True,
        follow_up_without_waiting=True,
    ),
    segmentation="improved",
    threshold_mode="adaptive",
)

CONFIGS: dict[str, EvalConfig] = {c.name: c for c in (PAPER, HARVESTBOT)}


def configs_named(choice: str) -> list[EvalConfig]:
    """``paper``, ``harvestbot`` or ``both`` as a list of configurations."""
    if choice == "both":
        return [PAPER, HARVESTBOT]
    try:
        return [CONFIGS[choice]]
    except KeyError:
        raise ConfigurationError(
            f"unknown configuration {choice!r} (expected paper, harvestbot or both)",
            key="--config",
        ) from None
