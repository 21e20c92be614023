"""The convex DO: the best LTI add-on DO the loop that runs allows, by Youla parametrization.

``youla`` parametrizes every DO that keeps the loop that runs stable, ``maps`` gives the
affine maps of the Youla parameter, ``problem`` states the hard bounds and objectives,
``solve`` solves them with cvxpy, ``realize`` realizes, reduces and certifies the DO,
``synthesis`` and ``method`` put it behind the DO-method interface, and ``tradeoff`` traces the
limit of performance (best PES against the Ms allowance and the noise cap).
"""
