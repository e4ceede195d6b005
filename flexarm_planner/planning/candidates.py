"""What a plan's candidates are: where they come from (:class:`CandidateSource`), which one a
plan kept (:class:`Candidate`, the service's ``candidate`` string and its candidate fields),
what a method's candidate generation hands to the selection (:class:`Proposal`), one scored
candidate as the selection and the refinement pass it on (:class:`Scored`), and the rounds the
selection scores them in (:data:`ROUNDS`, :data:`HEAD_ROUNDS`).

No ROS imports.
"""
from __future__ import annotations

import dataclasses
import enum

import numpy as np

from flexarm_planner.physics.box import box_correction, boxed_positions, clear_of_limits

__all__ = ["CandidateSource", "Candidate", "QC_CANDIDATE", "Scored", "Proposal", "ROUNDS",
           "HEAD_ROUNDS", "EXEMPLAR_RADIUS", "boxed_via", "boxed_proposal",
           "stepped_via",
           "selection_rounds", "round_candidates"]

#: A general model scores its stored exemplars (the PSO database of the paper's slice) only for
#: requests at most this far from them in its normalised inputs: far away (another start, another
#: duration) a transferred correction is no candidate, and scoring it costs time.  The radius
#: takes in the paper-slice goals of the development sets and leaves out nearly every general
#: request (their nearest distances: docs/history.md, "From code comments").
EXEMPLAR_RADIUS = 0.75


class CandidateSource(str, enum.Enum):
    """Where the kept via-points come from."""

    #: the plain quintic (method ``qc``, or the last fallback of the others)
    QC = "qc"
    #: a PSO search (method ``pso``, or ``bpnn`` outside the model's domain)
    PSO = "pso"
    #: the BPNN's correction
    NETWORK = "network"
    #: the correction of a nearest database request stored in the model
    EXEMPLAR = "exemplar"


@dataclasses.dataclass(frozen=True)
class Candidate:
    """The candidate a plan kept.

    Attributes:
        source: where it comes from.
        scale: factor of its correction (via-points - X0) that was kept, in (0, 1]; 1 for
            QC and the exemplars.
        exemplar: for ``EXEMPLAR``, its rank among the nearest database requests (1 = the
            nearest); None otherwise.
        head: for ``NETWORK``, which of the model's heads (``BpnnModel.heads``; 1 = the
            primary, the one the line search scales); 1 otherwise.

    ``str()`` is the service's ``candidate`` string: ``qc``, ``pso``, ``network``, a scaled
    one ``network x0.75``, another head ``network head 3``, ``exemplar 1``; :meth:`parse`
    reads it back.  :meth:`fields` are the service's candidate fields (``candidate_source``,
    ``candidate_head``, ...), :meth:`from_fields` reads them back."""

    source: CandidateSource
    scale: float = 1.0
    exemplar: int | None = None
    #: Gauss-Newton refinement steps applied to it online (:data:`REFINE_STEPS`); 0: none
    refined: int = 0
    head: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "source", CandidateSource(self.source))
        if int(self.refined) < 0:
            raise ValueError(f"refined counts steps, >= 0, got {self.refined}")
        if (self.source is CandidateSource.EXEMPLAR) != (self.exemplar is not None):
            raise ValueError("exemplar rank is given for, and only for, source 'exemplar'")
        if self.exemplar is not None and self.exemplar < 1:
            raise ValueError(f"exemplar rank counts from 1, got {self.exemplar}")
        if int(self.head) < 1 or (self.head != 1 and self.source is not CandidateSource.NETWORK):
            raise ValueError(f"head {self.head!r} is not valid for source {self.source.value} "
                             "(heads count from 1, and only the network has several)")
        if not 0.0 < self.scale <= 1.0 or (self.scale != 1.0 and self.source in (
                CandidateSource.QC, CandidateSource.EXEMPLAR)):
            raise ValueError(f"scale {self.scale!r} is not valid for source {self.source.value}")

    def __str__(self) -> str:
        gn = f" +gn{self.refined}" if self.refined else ""
        if self.source is CandidateSource.EXEMPLAR:
            return f"exemplar {self.exemplar}{gn}"
        head = f" head {self.head}" if self.head != 1 else ""
        if self.scale == 1.0:
            return self.source.value + head + gn
        return f"{self.source.value}{head} x{self.scale:g}{gn}"

    def fields(self) -> dict:
        """The candidate as the service's fields (and ``PlanResult.to_dict()``'s keys), 0
        where one does not apply: ``candidate_source`` (the source's value), ``candidate_head``
        (the head for ``network``, else 0), ``candidate_exemplar`` (the rank for ``exemplar``,
        else 0), ``candidate_scale`` (the scale; 0 for ``qc``, which has no correction) and
        ``refinement_steps``.  :meth:`from_fields` is the inverse."""
        network = self.source is CandidateSource.NETWORK
        return {"candidate_source": self.source.value,
                "candidate_head": int(self.head) if network else 0,
                "candidate_exemplar": int(self.exemplar or 0),
                "candidate_scale": 0.0 if self.source is CandidateSource.QC else float(self.scale),
                "refinement_steps": int(self.refined)}

    @classmethod
    def from_fields(cls, candidate_source: str, candidate_head: int = 0,
                    candidate_exemplar: int = 0, candidate_scale: float = 1.0,
                    refinement_steps: int = 0) -> "Candidate":
        """The candidate of :meth:`fields` (a service response's fields); raises ValueError
        for fields no candidate has (an unknown or empty source, a head for another source,
        ...)."""
        source = CandidateSource(candidate_source)
        if source is not CandidateSource.NETWORK and candidate_head != 0:
            raise ValueError(f"candidate_head {candidate_head} is given for source "
                             f"{source.value} (0: only the network has heads)")
        if source is not CandidateSource.EXEMPLAR and candidate_exemplar != 0:
            raise ValueError(f"candidate_exemplar {candidate_exemplar} is given for source "
                             f"{source.value} (0: only an exemplar has a rank)")
        if source is CandidateSource.QC and candidate_scale != 0.0:
            raise ValueError(f"candidate_scale {candidate_scale!r} is given for source qc "
                             "(0: it has no correction)")
        return cls(source,
                   scale=1.0 if source is CandidateSource.QC else float(candidate_scale),
                   exemplar=int(candidate_exemplar) if source is CandidateSource.EXEMPLAR
                   else None,
                   refined=int(refinement_steps),
                   head=int(candidate_head) if source is CandidateSource.NETWORK else 1)

    @classmethod
    def parse(cls, text: str) -> "Candidate":
        """The inverse of ``str()``; raises ValueError for any other text."""
        base, sep, gn = text.partition(" +gn")
        if sep:
            try:
                refined = int(gn)
                if refined < 1 or str(refined) != gn:
                    raise ValueError(gn)
            except ValueError:
                raise ValueError(f"not a candidate: {text!r}") from None
            return dataclasses.replace(cls.parse(base), refined=refined)
        source, _, rest = text.partition(" ")
        try:
            if source == CandidateSource.EXEMPLAR.value:
                return cls(CandidateSource.EXEMPLAR, exemplar=int(rest))
            words = rest.split(" ") if rest else []
            head = 1
            if words[:1] == ["head"] and len(words) >= 2:
                head = int(words[1])  # (0, 1 and "02" fail the round trip below)
                words = words[2:]
            if len(words) > 1 or (words and not words[0].startswith("x")):
                raise ValueError(rest)
            candidate = cls(CandidateSource(source), scale=float(words[0][1:]) if words else 1.0,
                            head=head)
            if str(candidate) != text:  # one spelling per candidate (e.g. no "x1")
                raise ValueError(text)
            return candidate
        except ValueError:
            raise ValueError(f"not a candidate: {text!r}") from None


QC_CANDIDATE = Candidate(CandidateSource.QC)

#: Factors of the correction scored per round, by source: the first round is the normal
#: answer (for the network a line search towards X0: the correction overshoots on some
#: requests; figures in docs/planning.md), a later one a fallback with a warning.
ROUNDS = {CandidateSource.NETWORK: ((1.0, 0.75, 0.5), (0.25,)),
          CandidateSource.PSO: ((1.0,), (0.5, 0.25))}
#: The network's rounds when the model has several heads: its heads are the first round's
#: candidates, unscaled: the line search of the primary head bought no suppression on general
#: development requests and let one more plan ring more than QC, for two more candidates
#: (figures in docs/history.md, "Several heads").
HEAD_ROUNDS = ((1.0,), (0.25,))


@dataclasses.dataclass(frozen=True, eq=False)
class Scored:
    """One scored candidate, as the selection keeps it and the refinement steps from it.

    Attributes:
        objective: J (eq. 53) of its trajectory under the paper model, at the planner's ``dt``.
        candidate: which candidate it is (with the refinement steps taken to reach it).
        knots: the trajectory's knots, (N+2, n, 3): start, via-points, goal.
        coefficients: the quintic coefficients of its N+1 segments, (N+1, n, 6).
        via_points: its via-points, (N, n, 3)."""

    objective: float
    candidate: Candidate
    knots: np.ndarray
    coefficients: np.ndarray
    via_points: np.ndarray


@dataclasses.dataclass(frozen=True)
class Proposal:
    """What a method's candidate generation hands to the selection step.

    via: the proposed via-points (N, n, 3); source: PSO or NETWORK (picks :data:`ROUNDS`);
    exemplars: further candidates of the first round (E, N, n, 3); fallback: the generation
    itself was a fallback; warnings: its warnings; label: what the warnings call the plan;
    deadline_reached: the allowed planning time stopped its search; heads: the network's
    other heads (heads - 1, N, n, 3), scored in the first round as they are (None: none)."""

    via: np.ndarray
    source: CandidateSource
    exemplars: np.ndarray
    fallback: bool
    warnings: tuple[str, ...]
    label: str
    deadline_reached: bool = False
    heads: np.ndarray | None = None


def boxed_via(via: np.ndarray, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray
              ) -> np.ndarray:
    """Via-points (..., N, n, 3) of corrections of X0 (N, n, 3) with their positions kept
    inside the joint limits [lower, upper] (n,) by the box map
    (:func:`~flexarm_planner.physics.box.box_correction` of the correction ``via - X0``): a
    copy, each position that the map leaves as it is (a correction with room to spare) bit
    for bit the input's."""
    if clear_of_limits(via[..., 0], lower, upper):
        return via.copy()
    p0 = np.clip(x0[..., 0], lower, upper)
    delta = via[..., 0] - p0
    bent = box_correction(delta, upper - p0, p0 - lower)
    out = via.copy()
    out[..., 0] = np.where(bent == delta, via[..., 0], p0 + bent)
    return out


def stepped_via(via: np.ndarray, step: np.ndarray, lower: np.ndarray, upper: np.ndarray
                ) -> np.ndarray:
    """``via + step`` (N, n, 3) with the step's position part bent by the box map
    (:func:`~flexarm_planner.physics.box.box_correction`) so that every via-point stays inside
    the joint limits [lower, upper] (n,): the joint limits as a constraint of the Gauss-Newton
    steps, not a check that rejects them.  Bit for bit ``via + step`` where the step leaves
    room to spare."""
    out = via + step
    if not clear_of_limits(out[..., 0], lower, upper):
        out[..., 0] = boxed_positions(via[..., 0], step[..., 0], lower, upper)
    return out


def boxed_proposal(proposal: Proposal, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray
                   ) -> Proposal:
    """The network's proposal with every via-point set (its own, the other heads', the
    exemplars') inside the joint limits by construction (:func:`boxed_via`), so that no
    candidate is lost to the limits of its via-points nor clipped after the fact.  A PSO
    proposal is returned as it is: its search box keeps the limits."""
    if proposal.source is not CandidateSource.NETWORK:
        return proposal
    return dataclasses.replace(
        proposal, via=boxed_via(proposal.via, x0, lower, upper),
        exemplars=boxed_via(proposal.exemplars, x0, lower, upper),
        heads=None if proposal.heads is None else boxed_via(proposal.heads, x0, lower, upper))


def selection_rounds(proposal: Proposal) -> tuple[tuple[float, ...], ...]:
    """The factors of the correction each of the selection's rounds scores
    (:data:`HEAD_ROUNDS` for a model with several heads, else :data:`ROUNDS`)."""
    heads = 0 if proposal.heads is None else len(proposal.heads)
    return HEAD_ROUNDS if heads else ROUNDS[proposal.source]


def round_candidates(proposal: Proposal, x0: np.ndarray, via: np.ndarray, r: int,
                     factors: tuple[float, ...]) -> tuple[np.ndarray, list[Candidate]]:
    """Round ``r``'s candidates (C, N, n, 3) and their labels: X0 + f (via - X0) for each of
    its ``factors``, and in the first round also the network's other heads and the exemplars,
    as they are."""
    heads = x0[None][:0] if proposal.heads is None else proposal.heads
    extra = np.concatenate([heads, proposal.exemplars])
    cands = np.concatenate([np.stack([x0 + f * (via - x0) for f in factors]),
                            extra if r == 0 else extra[:0]])
    labels = [Candidate(proposal.source, scale=f) for f in factors]
    if r == 0:
        labels += [Candidate(CandidateSource.NETWORK, head=k + 2) for k in range(len(heads))]
    labels += [Candidate(CandidateSource.EXEMPLAR, exemplar=k + 1)
               for k in range(len(cands) - len(labels))]
    return cands, labels
