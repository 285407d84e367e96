"""Experiment presets: the one place where sizes live (notebooks and the Makefile only name a preset).

``smoke`` runs the whole pipeline in minutes (CI, nbval); ``default`` is what ``make figures`` runs on a
2-core laptop; ``paper`` records the paper's scale (H = 1200, 500 episodes, 10 seeds) for a cluster.
Later stages add their fields here, documented the same way.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

OBJECTIVE_NAMES = ("aligned", "clip", "sign")
"""The RL training objectives (``colalib.learn.objective.OBJECTIVES``, tested equal; this module imports nothing of
the library)."""


@dataclass(frozen=True)
class World:
    """What the world does, apart from the paper's reward, H, action set, camera, W(t) and labels: the traffic and
    what rain does to the road. ``WORLDS`` names each setting; a preset picks one by name (``Preset.world``)."""

    traffic_mps: tuple[float, float]
    """The IDM cars' start and target speeds are each drawn from U(lo, hi) m/s; no car changes lanes."""
    mu_wet: float = 0.45
    """Tyre grip (a share of g) on a fully wet road, for cornering and braking (1.0 on a dry road)."""
    wetness: str = "rain"
    """How the road's wetness follows the weather z (``colalib.sim.weather.wetness``'s ``model``)."""


WORLDS: dict[str, World] = {
    "premise": World(traffic_mps=(12.0, 18.0)),
    "label_grip": World(traffic_mps=(12.0, 18.0), wetness="mode"),
    "capped": World(traffic_mps=(6.0, 10.0)),
}
"""``label_grip``: the world calibrated to the paper's premise with privileged scripted drivers (``colalib.sim.env``'s
docstring, stage 00's premise table): ``premise``'s traffic, and a road that is dry wherever the label is cloudy and
wets from the label boundary to z_r (``weather.wetness``'s ``mode``). ``premise``: the runs shipped until 2026-12-24,
whose wetness followed rain, so W(t) reached wetness 0.69 under the cloudy label. ``capped``: the runs shipped until
2026-12-23, whose slow traffic capped every competent driver near 10 m/s in every weather."""
DEFAULT_WORLD = "label_grip"
"""The world of every preset and of the env by default."""


@dataclass(frozen=True)
class Preset:
    """Sizes of every stage for one scale."""

    name: str
    # -- environment (all stages) --
    horizon: int
    """H: steps per episode at 20 Hz (paper: 1200 = 60 s)."""
    delta_t: float
    """Weather update interval dT in seconds for dynamic weather (the paper leaves it unstated; 1 s here)."""
    n_npc: int
    """Number of IDM traffic cars on the 578 m loop."""
    # -- stage 00: environment figures and the "mode matters" check --
    fig_frames: int
    """Frames in the Fig. 2 strip."""
    video_steps: int
    """Steps in the episode GIF (every 2nd frame is kept)."""
    check_episodes: int
    """Episodes per (scripted driver, weather) cell of the fast-vs-slow check."""
    check_horizon: int
    """Horizon of the fast-vs-slow check episodes."""
    # -- stage 02: weather classifier and beliefs --
    cls_episodes_stationary: int
    """Dataset episodes in each stationary mode (cloudy, rainy); 15 % each go to validation and test."""
    cls_episodes_dynamic: int
    """Dataset episodes under dynamic weather (W(0) drawn per episode)."""
    cls_steps: int
    """Steps per dataset episode."""
    cls_frame_every: int
    """Keep every n-th frame of a dataset episode."""
    cls_epochs: int
    """Classifier training epochs (one OneCycleLR cycle over all of them)."""
    belief_episodes: int
    """Dynamic-weather episodes (horizon H) on which the beliefs' transient accuracy is measured."""
    # -- stage 01: policies (colalib.learn.models) --
    dagger_episodes: int
    """DAgger warm start: episodes per round in each of cloudy, rainy and dynamic weather."""
    dagger_steps: int
    """Steps per DAgger episode (an episode also ends at a crash)."""
    dagger_rounds: int
    """DAgger rounds after the behaviour-cloning round 0."""
    dagger_max_epochs: int
    """Most epochs of each round's fit (it stops earlier when the held-out loss stops improving)."""
    gate_episodes: int
    """Validation episodes per weather on which the warm start is gated against its teacher."""
    a3c_workers: int
    """Worker processes of the legacy A3C trainer (paper: 12), used when ``trainer = "a3c"``."""
    meta_steps: int
    """Env steps of Algorithm 1 (theta_meta) and of MAML (theta_maml)."""
    rl_steps: int
    """Env steps of each single-mode RL run (theta_c, theta_r, theta_base, and the objective ablation's runs). Default
    300k: in a 150k-step probe of theta_c (KL weight 0.1) the best validation snapshot was the last one and the
    training returns were still rising (``colalib.learn.models.KL_COEF``)."""
    expert_rl_steps: int
    """Env steps of each RL run that starts from its own mode's expert (theta_c, theta_r, theta_aware and the
    objective ablation's runs, ``teachers = "experts"``; ``rl_steps`` with ``teachers = "one"``). Default 100k: from
    the experts' students, theta_c's six snapshots of a 300k run returned 229.9-234.7 (its student 234.1) and
    theta_r's best was the first (50k; the last 147.3), on the snapshot-validation seeds at root seed 0."""
    rl_max_episodes: int | None
    """Also stop each A3C run after this many episodes (paper: 500); None: steps only (A3C only)."""
    a2c_envs: int
    """Envs stepped in lockstep by the synchronous trainer (half in each mode of Z for meta and MAML)."""
    a2c_workers: int
    """Env worker processes of the synchronous trainer (0: in the training process; same numbers)."""
    critic_warmup_steps: int
    """Env steps at the start of each RL run in which only the critic learns (the warm start's returns)."""
    snapshots: int
    """Snapshots kept per RL run; the model is the one with the best validation return."""
    val_episodes: int
    """Validation episodes per weather for each snapshot choice (seeds disjoint from every evaluation stream). 30 at
    default (was 10): crashes come from a few traffic scenes, not from every seed alike (two of the first 20
    validation seeds crashed every probed RL rain snapshot, which crashed once or never on 40 other seeds;
    ``colalib.learn.models``), so a choice on 10 seeds rests on one or two scenes."""
    eval_episodes: int
    """Evaluation episodes per (policy, weather) cell, on paired seeds."""
    dz_episodes: int
    """Trajectories of theta_meta stored in D_z per training mode."""
    q_iterations: int
    """Most fitted-Q iterations of Q_c and Q_r (``colalib.learn.qlearning``; held-out TD error stops them earlier)."""
    # -- stages 03-06: COLA and the baselines (colalib.adapt.cola, colalib.adapt.baselines) --
    cola_episodes: int
    """Dynamic-weather evaluation episodes per method of stages 04-06, and of stage 03's oracle and MAML (paired
    seeds: the first of stage 03's)."""
    cola_main_episodes: int
    """Dynamic-weather episodes of stage 03's main arms (COLA, meta, base, Q-mix, the switch arms, aware): enough to
    see a few per cent of the meta policy's return (100 at default: in the seed-0 run shipped before 2026-12-24
    theta_meta's return had mean 114.0 and standard deviation 35.7 over 20 episodes, so over 100 the standard error
    of one arm's mean is 3.1 % of it, and pairing only narrows a difference's)."""
    oracle_rollouts: int
    """K-step futures the oracle rolls out per solve."""
    oracle_replan: int
    """The oracle re-solves every this many steps (cost saving; 1 = every step)."""
    warm_temperatures: tuple[float, ...] = (1.0, 0.6, 0.4, 0.25)
    """Candidate temperatures of the warm start's logits (``colalib.learn.temperature.sharpen``); stage 01 keeps the one
    with the best mean return on the temperature seeds (1.0: the fitted DAgger student as it is)."""
    temperature_episodes: int = 20
    """Episodes per weather and candidate temperature (``models.temperature_seeds``)."""
    cls_weak_subsets: tuple[str, ...] = ("stationary", "episodes=1", "episodes=2")
    """Training subsets of the weaker classifiers (``classifier.subset_train``); stage 02 keeps the one whose
    validation accuracy is nearest the paper's 91.7 %, for the filter ablation of stage 04."""
    cola_val_episodes: int = 8
    """Dynamic-weather validation episodes per candidate step rule (stage 03's choice; seeds disjoint from the
    evaluation seeds, ``seeding.cola_validation_seeds``)."""
    cola_K: int = 10
    """Lookahead horizon K of the main results."""
    cola_steps: tuple[tuple[str, float], ...] = (("fixed", 0.1), ("fixed", 1.0), ("fixed", 10.0), ("fixed", 30.0),
                                                 ("fixed", 100.0), ("trust_region", 0.01), ("trust_region", 0.05),
                                                 ("trust_region", 0.2))
    """COLA's candidate step rules (rule, size): alpha of the fixed step or delta of the trust region. Stage 03 keeps
    the best on validation seeds; stage 05 reports all of them and step 0 (= theta_meta) on the evaluation seeds.
    The sweep reaches steps that break the policy: on 8 validation seeds of stage 03's stream (a default theta_meta
    of the previous world, ``results/probes/step_sweep_56``) alpha 10 moved the mean per-step KL to 0.39 nats and the
    speed by -0.005 [-0.007, -0.002], alpha 100 to 7.2 nats, -0.11 and 6 crashes in 8 (30 lies between); delta 0.05
    by 0.028 nats and no measurable speed, delta 0.2 by 0.12 nats and -0.003 [-0.005, -0.001]."""
    k_values: tuple[int, ...] = (5, 10, 20)
    """Lookahead horizons of Table K (stage 05)."""
    all_params_episodes: int = 2
    """Dynamic-weather episodes of the all-actor-parameters COLA variant (stage 05; exact path, ~2 s per step)."""
    all_params_horizon: int = 30
    """Horizon of those episodes (the head variant runs on the same seeds and horizon beside it)."""
    sens_maml_alpha: tuple[float, ...] = (0.0, 0.001)
    """Other online step sizes alpha tried for the MAML baseline beside its training value (stage 05)."""
    specialist_objectives: tuple[str, ...] = ("aligned",)
    """Candidate training objectives (``colalib.learn.objective``) of the specialists theta_c and theta_r: each is
    trained under every one from the same warm start, seeds and budget, and stage 01 keeps the one whose chosen
    snapshot has the best mean return on the snapshot-validation seeds (``colalib.learn.choice``; ties go to the
    first). One candidate by default: over the three seeds of the runs shipped before 2026-12-24 the aligned and clip
    candidates differed by at most 2.6 on the validation seeds (clip chosen 3 of 6 times, by 0.9-2.6), and at seed 0
    clip - aligned's CIs on the evaluation seeds contained 0 for both specialists, so the second candidate (33-65
    min per seed) changed no measured result; the objective ablation (seed 0) still trains every objective.
    ``("aligned", "clip")`` restores the choice; ``("sign",)`` is the paper's wording. Other objectives than
    ``aligned`` need ``trainer = "a2c"``."""
    trainer: str = "a2c"
    """RL trainer of stage 01: ``a2c`` (synchronous, deterministic; this artifact's choice) or ``a3c`` (the paper's
    asynchronous trainer)."""
    teachers: str = "experts"
    """Where the RL models start (``colalib.learn.models.WARM_STARTS``): ``experts`` (each specialist from its mode's
    expert, the mode-aware policy from the mode-aware expert, the meta family from the best mode-agnostic rule) or
    ``one`` (every model from the mode-agnostic rule's warm start, as the runs before 2026-12-24)."""
    specialist_weathers: str = "regions"
    """Where theta_c and theta_r are distilled and trained (``colalib.learn.roles``): ``regions`` (each in its mode's
    region, ``colalib.sim.weather.REGIONS``: half the episodes in the mode, half in the weathers W(t) visits under its
    label; a deviation, measured there) or ``stationary`` (the paper's: in z_c and z_r only)."""
    world: str = DEFAULT_WORLD
    """The world's setting (``WORLDS``): traffic speeds and the wet road's grip (every stage's env)."""
    expert_val_episodes: int = 10
    """Validation episodes per setting of the experts' family and weather (stage 00's expert choice; seeds disjoint
    from every evaluation stream)."""
    premise_episodes: int = 30
    """Paired episodes per (expert, weather) cell of stage 00's premise table."""
    seed: int = 0
    """Root seed; every other seed derives from it through ``colalib.pipeline.seeding``."""

    def __post_init__(self):
        if self.world not in WORLDS:
            raise ValueError(f"preset {self.name!r}: unknown world {self.world!r}; use one of {sorted(WORLDS)}")
        if self.teachers not in ("experts", "one"):
            raise ValueError(f"preset {self.name!r}: unknown teachers {self.teachers!r}; use 'experts' or 'one'")
        if self.specialist_weathers not in ("regions", "stationary"):
            raise ValueError(f"preset {self.name!r}: unknown specialist_weathers {self.specialist_weathers!r}; use "
                             "'regions' or 'stationary' (the paper's)")
        if self.trainer not in ("a2c", "a3c"):
            raise ValueError(f"preset {self.name!r}: unknown trainer {self.trainer!r}; use 'a2c' or 'a3c'")
        if not self.warm_temperatures or not all(t > 0 for t in self.warm_temperatures):
            raise ValueError(f"preset {self.name!r}: warm_temperatures must be positive numbers, got "
                             f"{self.warm_temperatures!r}; (1.0,) keeps the fitted warm start")
        objectives = OBJECTIVE_NAMES
        if not self.specialist_objectives or any(o not in objectives for o in self.specialist_objectives) or len(
                set(self.specialist_objectives)) != len(self.specialist_objectives):
            raise ValueError(f"preset {self.name!r}: specialist_objectives must be distinct names from {objectives}, "
                             f"got {self.specialist_objectives!r}; ('aligned',) trains the specialists on one")
        if self.trainer != "a2c" and self.specialist_objectives != ("aligned",):
            raise ValueError(f"preset {self.name!r}: specialist_objectives {self.specialist_objectives!r} need "
                             f"trainer 'a2c' (the A3C trainer has the aligned objective only); use ('aligned',)")
        if self.cola_main_episodes < self.cola_episodes:
            raise ValueError(f"preset {self.name!r}: cola_main_episodes ({self.cola_main_episodes}) must be >= "
                             f"cola_episodes ({self.cola_episodes}): the oracle and MAML run the first of its seeds")
        for rule, size in self.cola_steps:
            if rule not in ("fixed", "trust_region") or not size > 0:
                raise ValueError(f"preset {self.name!r}: bad COLA step candidate {(rule, size)!r}; use ('fixed', "
                                 "alpha > 0) or ('trust_region', delta > 0)")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def model_fields(self) -> dict:
        """The fields a trained model can depend on: all but ``MODEL_INDEPENDENT_FIELDS``. Model keys hold these
        values instead of this module's code, so changing a later stage's size reruns that stage (its key holds
        every field) but retrains no model."""
        return {k: v for k, v in self.to_dict().items() if k not in MODEL_INDEPENDENT_FIELDS}


MODEL_INDEPENDENT_FIELDS = frozenset({
    "fig_frames", "video_steps", "premise_episodes",  # stage 00's figures and premise table
    "eval_episodes",  # stage 01's evaluation of the trained models (not their training or snapshot choice)
    "cls_episodes_stationary", "cls_episodes_dynamic", "cls_steps", "cls_frame_every", "cls_epochs",
    "cls_weak_subsets", "belief_episodes",  # stage 02
    "cola_main_episodes", "cola_K", "cola_steps", "k_values", "oracle_rollouts", "oracle_replan", "all_params_episodes",
    "all_params_horizon", "sens_maml_alpha",  # stages 03-06
    "specialist_objectives",  # which candidate stage 01 keeps: each candidate's model has its own objective's key
})
"""Preset fields that no trained model (stage 01's files, ``colalib.learn.models``) reads: a test
(``tests/test_layout.py``) checks that none of them is named in any module a model's key hashes."""


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke", horizon=200, delta_t=1.0, n_npc=6,
        fig_frames=6, video_steps=40, check_episodes=4, check_horizon=600,
        cls_episodes_stationary=3, cls_episodes_dynamic=6, cls_steps=120, cls_frame_every=3, cls_epochs=1,
        cls_weak_subsets=("stationary",), warm_temperatures=(1.0, 0.5), temperature_episodes=1,
        belief_episodes=3,
        dagger_episodes=1, dagger_steps=40, dagger_rounds=1, dagger_max_epochs=1, gate_episodes=2,
        a3c_workers=1, meta_steps=416, rl_steps=416, expert_rl_steps=416, rl_max_episodes=None, a2c_envs=2,
        a2c_workers=0, critic_warmup_steps=32, snapshots=2, val_episodes=1, eval_episodes=3, dz_episodes=2,
        q_iterations=1, cola_episodes=2, cola_main_episodes=3, cola_val_episodes=1, oracle_rollouts=2, oracle_replan=10,
        all_params_episodes=1, all_params_horizon=6, expert_val_episodes=1, premise_episodes=3,
        specialist_objectives=("aligned", "clip"),  # CI exercises the choice (the ablation trains both anyway)
    ),
    "default": Preset(
        name="default", horizon=1200, delta_t=1.0, n_npc=6,
        fig_frames=8, video_steps=400, check_episodes=20, check_horizon=1200,
        cls_episodes_stationary=16, cls_episodes_dynamic=48, cls_steps=600, cls_frame_every=2, cls_epochs=6,
        belief_episodes=40,
        dagger_episodes=24, dagger_steps=600, dagger_rounds=4, dagger_max_epochs=12, gate_episodes=30,
        a3c_workers=2, meta_steps=200_000, rl_steps=300_000, expert_rl_steps=100_000,
        rl_max_episodes=None, a2c_envs=16, a2c_workers=2,
        critic_warmup_steps=20_000, snapshots=6, val_episodes=30, eval_episodes=20, dz_episodes=8, q_iterations=8,
        cola_episodes=20, cola_main_episodes=100, cola_val_episodes=8, oracle_rollouts=4, oracle_replan=5,
        all_params_episodes=2, all_params_horizon=30,
    ),
    "paper": Preset(
        name="paper", horizon=1200, delta_t=1.0, n_npc=6,
        fig_frames=8, video_steps=1200, check_episodes=100, check_horizon=1200,
        cls_episodes_stationary=100, cls_episodes_dynamic=300, cls_steps=1200, cls_frame_every=2, cls_epochs=20,
        belief_episodes=500,
        dagger_episodes=30, dagger_steps=1200, dagger_rounds=6, dagger_max_epochs=30, gate_episodes=100,
        a3c_workers=12, meta_steps=1_000_000, rl_steps=1_000_000, expert_rl_steps=1_000_000,
        rl_max_episodes=500, a2c_envs=48, a2c_workers=12,
        critic_warmup_steps=60_000, snapshots=10, val_episodes=30, eval_episodes=500, dz_episodes=50,
        q_iterations=20, temperature_episodes=50,
        cola_episodes=500, cola_main_episodes=500, cola_val_episodes=50, oracle_rollouts=8, oracle_replan=1,
        all_params_episodes=20, all_params_horizon=1200, expert_val_episodes=30, premise_episodes=100,
    ),
}


SEED_SUFFIX = re.compile(r"^(?P<base>[a-z]+)-seed(?P<seed>[0-9]+)$")
"""``<preset>-seed<N>``: the preset at root seed N, with its own results folder (the training-seed study)."""


def get_preset(name: str) -> Preset:
    """The preset called ``name``; ``<preset>-seed<N>`` is that preset at root seed N (``results/<name>/``, every
    seed derived from N). An unknown name raises with the valid choices."""
    m = SEED_SUFFIX.match(name) if isinstance(name, str) else None
    if m and m["base"] in PRESETS:
        return dataclasses.replace(PRESETS[m["base"]], name=name, seed=int(m["seed"]))
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown preset {name!r}; choose one of {sorted(PRESETS)}, or <preset>-seed<N> for root seed N "
            "(e.g. `make figures PRESET=smoke`, `PRESET=default-seed1`)"
        ) from None
