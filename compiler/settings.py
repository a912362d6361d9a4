"""The learning settings shared by ``graspaff learn``, ``report`` and ``build``.

One object, :data:`DEFAULT_SETTINGS`, holds every default that decides which networks come
out of the trials: the structure score's ESS, layering, the parameter prior's ESS and the
DP+MCMC convergence rule. The report and the table builder both learn through it, so the
report evaluates the networks the table ships (its header says so, and names any setting
given differently on the command line).

* ``layering`` is on: the thesis's DP topology (Figure 12a, 4.3.1) was found with
  interventional data *and* layering; without it the always-intervened object features have
  no data for their own families and their edges are left to the prior, which spreads the
  DP+MCMC sample over thousands of DAGs that predict alike.
* DP+MCMC runs ``mcmc_chains`` seeded chains of ``mcmc_samples`` kept samples each, doubled
  until the between-chain spread of every edge frequency is below ``mcmc_tol`` or a chain
  holds ``mcmc_max_samples`` (then the result says the bound was hit).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace

from graspaff.argtypes import Number, Whole

__all__ = ["BuildSettings", "DEFAULT_SETTINGS", "LAYERING_HELP", "LearningSettings",
           "add_mcmc_arguments", "mcmc_options_from_args"]


@dataclass(frozen=True)
class LearningSettings:
    """Everything that shapes the learned networks (see the module docstring)."""

    structure_ess: float = 10.0
    layering: bool = True
    param_ess: float | None = None          # None: 10 % of the training rows (thesis 4.4)
    mcmc_chains: int = 4
    mcmc_samples: int = 5000                 # kept samples per chain in the first round
    mcmc_max_samples: int = 160_000          # bound per chain
    mcmc_tol: float = 0.01                   # target between-chain spread of edge frequencies
    mcmc_burn_in: int = 500

    def mcmc_options(self) -> dict:
        """The ``dpmcmc`` options of :func:`~graspaff.compiler.learn.structure.learn_structure`."""
        return {"chains": self.mcmc_chains, "samples": self.mcmc_samples,
                "max_samples": self.mcmc_max_samples, "tol": self.mcmc_tol,
                "burn_in": self.mcmc_burn_in}

    def replace(self, **changes) -> "LearningSettings":
        """A copy with ``changes`` (None values are ignored: "not given on the command line")."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    def differences(self, other: "LearningSettings") -> dict:
        """Fields where ``self`` differs from ``other``: name → (self, other)."""
        a, b = asdict(self), asdict(other)
        return {k: (a[k], b[k]) for k in a if a[k] != b[k]}

    def to_json(self) -> dict:
        return asdict(self)


DEFAULT_SETTINGS = LearningSettings()


@dataclass(frozen=True)
class BuildSettings:
    """Everything :func:`graspaff.compiler.tabulate.rebuild` needs besides its inputs and outputs:
    the networks to ship, the learning settings, and how the table's answers are made.

    ``default`` is the network queries use (``None``: the first of ``networks``, so a single
    ``--networks k2`` is its own default); ``unknown`` / ``pea_prior`` ``None`` take the
    documented defaults; ``built_at`` ``None`` takes ``SOURCE_DATE_EPOCH`` or the newest
    trial; ``protocol`` False builds for in-process use only. The DP+MCMC options live in
    ``learning``; ``mcmc_max_given`` says its ``max_samples`` came from the user (else the
    build's plan picks the bound that fits ``max_seconds``); ``mcmc_budget`` bounds DP+MCMC
    in wall-clock seconds; ``max_bytes`` / ``max_seconds`` (``None``: 1 GiB, 60 s) are what
    the plan may use before it refuses; ``max_parents`` the learners' fan-in;
    ``next_trial`` stores the NEXT choice; ``interval_bootstrap`` the resamples the
    intervals average structures over (``None``: the default, 0: off).
    """

    networks: tuple[str, ...] = ("dp", "dpmcmc", "k2", "en", "bma")
    default: str | None = None
    seed: int = 0
    learning: LearningSettings = DEFAULT_SETTINGS
    unknown: str | None = None
    pea_prior: str | None = None
    intervals: bool = True
    interval_level: float = 0.9
    protocol: bool = True
    built_at: int | None = None
    max_parents: int | None = None
    mcmc_max_given: bool = False
    mcmc_budget: float | None = None
    max_bytes: int | None = None
    max_seconds: float | None = None
    next_trial: bool = True
    interval_bootstrap: int | None = None

    def __post_init__(self):
        object.__setattr__(self, "networks", tuple(self.networks))

    @property
    def default_network(self) -> str | None:
        """``default``, else the first network."""
        return self.default if self.default is not None else (self.networks[0] if self.networks else None)

    def replace(self, **changes) -> "BuildSettings":
        """A copy with ``changes`` (unlike :meth:`LearningSettings.replace`, None is a value)."""
        return replace(self, **changes)

LAYERING_HELP = ("layering is ON by default in learn, report and build (thesis 4.3.1, Fig. 12a: "
                 "edges only between schema layers); --no-layering turns it off")


def add_mcmc_arguments(p: argparse.ArgumentParser, *, samples_flag: str = "--samples") -> None:
    """The DP+MCMC convergence options (defaults from :data:`DEFAULT_SETTINGS`)."""
    d = DEFAULT_SETTINGS
    p.add_argument("--chains", type=Whole(1), default=None,
                   help=f"DP+MCMC: independent seeded chains (default {d.mcmc_chains})")
    p.add_argument(samples_flag, dest="samples", type=Whole(1), default=None,
                   help=f"DP+MCMC: kept samples per chain in the first round (default "
                        f"{d.mcmc_samples}); doubled until converged")
    p.add_argument("--max-samples", type=Whole(1), default=None,
                   help=f"DP+MCMC: bound on the samples per chain (default {d.mcmc_max_samples}, "
                        f"or {d.mcmc_max_samples // d.mcmc_samples} x --samples when that is given)")
    p.add_argument("--mcmc-tol", type=Number(0), default=None,
                   help=f"DP+MCMC: sample until the between-chain spread of every edge "
                        f"frequency is below this (default {d.mcmc_tol}; 0: exactly --samples)")
    p.add_argument("--burn-in", type=Whole(0), default=None,
                   help=f"DP+MCMC: burn-in steps per chain (default {d.mcmc_burn_in})")


def mcmc_options_from_args(args: argparse.Namespace, base: LearningSettings = DEFAULT_SETTINGS) -> LearningSettings:
    """``base`` with the DP+MCMC options given on the command line."""
    bound = args.max_samples
    if bound is None and args.samples is not None:
        # test-sized settings are honoured: the bound follows --samples as the defaults' does
        bound = args.samples * max(1, base.mcmc_max_samples // base.mcmc_samples)
    s = base.replace(mcmc_chains=args.chains, mcmc_samples=args.samples,
                     mcmc_max_samples=bound, mcmc_tol=args.mcmc_tol,
                     mcmc_burn_in=args.burn_in)
    if s.mcmc_max_samples < s.mcmc_samples:
        s = replace(s, mcmc_max_samples=s.mcmc_samples)
    return s
