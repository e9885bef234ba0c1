"""Communication-fault diagnosis of thesis Ch. 3: who is faulty, decided by each vehicle.

- :mod:`~drhc_env.diagnosis.undirected` (§3.2.1), :mod:`~drhc_env.diagnosis.directed`
  (§3.2.2), :mod:`~drhc_env.diagnosis.txrx` (§3.2.3): the diagnosers;
- :mod:`~drhc_env.diagnosis.layer`: what the env runs each step;
- :mod:`~drhc_env.diagnosis.scoring`: detection latency, false positives and negatives;
- :mod:`~drhc_env.diagnosis.reliability`: eqs. 3.1–3.4 and their Monte Carlo check (§3.3).
"""

from __future__ import annotations

from drhc_env.diagnosis.base import Belief, Diagnoser, DiagnosisGraphError, beliefs_from_ages
from drhc_env.diagnosis.config import DIAGNOSIS_MODES, DiagnosisConfig, parse_diagnosis
from drhc_env.diagnosis.directed import DirectedDiagnoser
from drhc_env.diagnosis.factory import DIAGNOSERS, make_diagnoser
from drhc_env.diagnosis.txrx import TxRxDiagnoser
from drhc_env.diagnosis.undirected import UndirectedDiagnoser

__all__ = [
    "DIAGNOSERS",
    "DIAGNOSIS_MODES",
    "Belief",
    "Diagnoser",
    "DiagnosisConfig",
    "DiagnosisGraphError",
    "DirectedDiagnoser",
    "TxRxDiagnoser",
    "UndirectedDiagnoser",
    "beliefs_from_ages",
    "make_diagnoser",
    "parse_diagnosis",
]
