"""Controllers: QP assembly and solve (:mod:`.qp`) and the CLF-ECBF priority hierarchy.

:mod:`aiauv_gym.control.qp` is the one place where quadratic programs are built
and solved; :mod:`aiauv_gym.control.hierarchy` turns CLF and ECBF rows into the
strict-priority sequence of QPs of the thesis, Algorithm 1.
"""
