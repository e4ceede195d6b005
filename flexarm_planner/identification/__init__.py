"""Identification of an arm's springs from a measured response (``flexarm identify``).

:mod:`.excitation` designs the motion that excites every mode, :mod:`.recording` holds what
the arm's sensors measured during it, :mod:`.fit` fits the stiffness and the damping ratio of
each spring to the recording (a tip payload is the nominal arm's: docs/your_arm.md).
Pure: no ROS imports.
"""
