"""Named generator presets: how fast the rig moves, whether objects move, sensor effects."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from tcstereo_cli.synth.trajectory import MotionStyle

__all__ = ["PRESETS", "Preset", "get_preset"]


@dataclass(frozen=True)
class Preset:
    """Generator settings.

    Attributes:
        name: preset name.
        motion: camera path style.
        dynamic: whether some objects move independently.
        effects: sensor-effect strength, 0 (off) .. 1 (strong): it scales the effects' ranges
            (all but the JPEG quality's) and the chance of JPEG (:mod:`tcstereo_cli.synth.effects`).
            The right view's own gain, bias and gamma deviations are drawn from a range twice
            the left's; its blur, noise and JPEG quality from the same range as the left's.
        objects: inclusive range of the number of scene objects.
    """

    name: str
    motion: MotionStyle = field(default_factory=MotionStyle)
    dynamic: bool = False
    effects: float = 0.0
    objects: tuple[int, int] = (5, 40)

    def with_dynamic(self, dynamic: bool | None) -> "Preset":
        """A copy with ``dynamic`` overridden (``None`` keeps the preset's)."""
        return self if dynamic is None else replace(self, dynamic=dynamic)


PRESETS: dict[str, Preset] = {
    "easy": Preset(
        "easy", MotionStyle(speed_mps=0.4, turn_rate_dps=4.0, jitter_m=0.002, jitter_deg=0.1, stop_prob=0.0),
        dynamic=False, effects=0.0,
    ),
    "hard": Preset(
        "hard", MotionStyle(speed_mps=1.6, turn_rate_dps=25.0, jitter_m=0.015, jitter_deg=1.0, stop_prob=0.3),
        dynamic=True, effects=1.0,
    ),
}


def get_preset(name: str) -> Preset:
    """The preset called ``name`` (``easy`` or ``hard``); ``ValueError`` names the choices otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown synth preset {name!r}; choose one of {', '.join(sorted(PRESETS))}") from None
