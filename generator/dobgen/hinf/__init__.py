"""The paper's H-infinity DO: weights, generalized plant, LMI synthesis and its certificate.

``weights`` builds W_base, W_peak and W (eqs. 4-6), ``genplant`` the generalized plant of
eq. 16, ``conditioning`` scales it, ``lmi`` solves the LMIs of Theorem 1 and reconstructs the
DO, ``certificate`` records every check that backs the design, ``bandwidth`` is the one
weight-bandwidth search (the Ms limit and the robust population search), ``problem`` and
``method`` put it behind the DO-method interface.
"""
