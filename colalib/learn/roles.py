"""Which warm start each RL model of stage 01 starts from, and in which weathers each is trained and chosen.

The paper trains its specialists theta_c, theta_r in the stationary modes z_c, z_r. Here (``Preset.specialist_weathers
= "regions"``, a deviation) each is trained in its mode's region (``colalib.sim.weather.REGIONS``): half the episodes
in the mode, half in a stationary weather that W(t) visits under the mode's label. Measured reason: trained on z_c
and z_r alone, the switch arm of the two crashed in 6 of 30 dynamic-weather probe episodes where the privileged
switch of their experts crashed in none (``tools/mode_region_probe.py``; docs/history.md). ``"stationary"`` is the
paper's choice.

theta_r starts from the mode-agnostic warm start when stage 00 chose the same driver for the rain and the
mode-agnostic roles (the same teacher, distilled on more states in every weather; ``warm_role``); otherwise stage 01
chooses between the two on the validation seeds (``colalib.learn.starts``).
"""

from __future__ import annotations

from colalib.sim.weather import MODES, REGIONS, WEATHERS

RL_MODELS = {"theta_meta": "meta", "theta_c": "cloudy", "theta_r": "rainy", "theta_base": "dynamic",
             "theta_maml": "maml", "theta_aware": "dynamic"}
"""Each RL model's training mode in the paper (``rl_mode``: this preset's)."""
WARM_STARTS = {"theta_meta": "agnostic", "theta_c": "cloudy", "theta_r": "rainy", "theta_base": "agnostic",
               "theta_maml": "agnostic", "theta_aware": "aware"}
"""The expert (``colalib.sim.experts.ROLES``) whose warm start each RL model starts from (``teachers="experts"``)."""
ROLE_WEATHERS = {**{m: (m,) for m in MODES}, "aware": ("dynamic",), "agnostic": WEATHERS}
"""The weathers each expert's DAgger data is recorded in with stationary specialists (``role_weathers``): the one it
is chosen in; the mode-agnostic rule, which every model of the meta family starts from, in all three."""
ROLE_MODES = {**ROLE_WEATHERS, "agnostic": MODES}
"""The weathers each warm start's temperature is chosen and its gate is run in (``role_modes``)."""
REGION_OF = {mode: region for region, mode in zip(REGIONS, MODES)}
"""A mode's region: cloudy -> cloudy_region, rainy -> rainy_region."""


def _regional(preset, weather: str) -> str:
    return REGION_OF.get(weather, weather) if preset.specialist_weathers == "regions" else weather


def rl_mode(preset, name: str) -> str:
    """The training mode of RL model ``name`` (``RL_MODELS``, the specialists' in their regions under
    ``specialist_weathers = "regions"``)."""
    check_name(name)
    return _regional(preset, RL_MODELS[name])


def _role(preset, role: str, table: dict) -> tuple[str, ...]:
    check_role(role)
    return tuple(_regional(preset, w) for w in table[role]) if role in MODES else table[role]


def role_weathers(preset, role: str) -> tuple[str, ...]:
    """The weathers a role's DAgger data is recorded in (``ROLE_WEATHERS``; a mode expert's region under
    ``regions``)."""
    return _role(preset, role, ROLE_WEATHERS)


def role_modes(preset, role: str) -> tuple[str, ...]:
    """The weathers a role's warm start is sharpened and gated in (``ROLE_MODES``; a mode expert's region under
    ``regions``)."""
    return _role(preset, role, ROLE_MODES)


def model_modes(preset, name: str) -> tuple[str, ...]:
    """The weathers a model's snapshot is chosen in: its training mode; both of Z for theta_meta; dynamic for the
    base policy and for unadapted theta_MAML."""
    return {"meta": MODES, "maml": ("dynamic",)}.get(RL_MODELS[name], (rl_mode(preset, name),))


def same_driver(a: dict, b: dict) -> bool:
    """Whether two expert settings (``colalib.sim.experts``) are the same driver (their names aside)."""
    return {k: v for k, v in a.items() if k != "name"} == {k: v for k, v in b.items() if k != "name"}


def warm_role(preset, name: str, experts: dict | None = None) -> str:
    """The expert whose warm start RL model ``name`` starts from: ``WARM_STARTS`` (``teachers = "experts"``), but
    the mode-agnostic one for theta_r when ``experts`` (stage 00's choice, ``colalib.learn.models.experts``) has
    the same driver for the rain and the mode-agnostic roles; every model from the mode-agnostic one with
    ``teachers = "one"``. Without ``experts``, ``WARM_STARTS``'s role (an upper bound of the warm starts to build)."""
    check_name(name)
    if preset.teachers != "experts":
        return "agnostic"
    role = WARM_STARTS[name]
    if role == "rainy" and experts is not None and same_driver(experts["rainy"], experts["agnostic"]):
        return "agnostic"
    return role


def check_name(name: str) -> None:
    if name not in RL_MODELS:
        raise ValueError(f"unknown RL model {name!r}; one of {sorted(RL_MODELS)}")


def check_role(role: str) -> None:
    if role not in ROLE_WEATHERS:
        raise ValueError(f"unknown expert role {role!r}; one of {sorted(ROLE_WEATHERS)}")
