"""The plant P and the nominal model Pn: from sections, a state space or measured data.

``build`` realizes P (eq. 7, eq. 18) and Pn (eq. 19) from the spec, ``frd`` reads a measured
frequency response and fits a rational model to it (relaxed vector fitting), and
``population`` builds the members of a plant population (section variations, corners,
samples and explicit variants) for robust design and verification.
"""
