"""acship: learning-based control of autonomous ships (AC-TDC on CyberShip II).

Spec decisions are cited as D1, D2, ... (``shared/spec/ACTDC.md``); paper
equations as "eq. N" (Esfahani and Szlapczynski, J. Mar. Sci. Technol. 2021).
"""

__version__ = "0.1.0"
