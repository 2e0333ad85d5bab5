"""The seven methods of the paper's Table 1: which of its ideas each uses."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Method:
    """Which of the paper's ideas a method uses (Table 1 rows)."""

    personal: bool  # r_hat in the reward
    adversarial: bool  # alpha * r_bar in the reward
    advra: bool  # AdvRA spreads r_bar over steps (else 1 at the failure step)
    ci: bool  # CI picks contributors (else every NPC is a class-1 contributor)
    psrbp: bool  # D+/D- partition (else one buffer)

    @property
    def attacks_only(self) -> bool:
        """The paper's Attacker: r_bar alone, paid for every failure of the player (crashing into it
        too), so no naturalness rule applies to it: credit 'keep', validation by player failure %."""
        return self.adversarial and not self.personal


METHODS: dict[str, Method] = {
    "good": Method(personal=True, adversarial=False, advra=False, ci=False, psrbp=False),
    "attacker": Method(personal=False, adversarial=True, advra=False, ci=False, psrbp=False),
    "p-adv": Method(personal=True, adversarial=True, advra=False, ci=False, psrbp=False),
    "p-adv-advra": Method(personal=True, adversarial=True, advra=True, ci=False, psrbp=False),
    "p-adv-advra-ci": Method(personal=True, adversarial=True, advra=True, ci=True, psrbp=False),
    "p-adv-psrbp": Method(personal=True, adversarial=True, advra=False, ci=False, psrbp=True),
    "failmaker": Method(personal=True, adversarial=True, advra=True, ci=True, psrbp=True),
}
METHOD_LABELS = {
    "good": "Good Agent",
    "attacker": "Attacker",
    "p-adv": "P-Adv",
    "p-adv-advra": "P-Adv_AdvRA",
    "p-adv-advra-ci": "P-Adv_AdvRA_CI",
    "p-adv-psrbp": "P-Adv_PS-RBP",
    "failmaker": "FailMaker-AdvRL",
}
