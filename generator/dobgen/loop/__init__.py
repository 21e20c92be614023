"""The loop that runs: the outer loop C, the sampled loop, its figures with and without a DO.

``outer`` designs the outer-loop controller (eqs. 19-20), ``sampled`` and ``running`` build
the loop that runs (plant ZOH, discrete controllers, delay) as one frozen type every later
stage takes, ``method`` is the DO-method interface both methods implement, ``analysis``,
``evaluation`` and ``figures`` give the loop figures (Table 2, Ms, margins, PES),
``disturbances`` and ``baselines`` the disturbances and the conventional DO, ``population``
the loop on a plant population and ``data`` the loop on measured data.
"""
