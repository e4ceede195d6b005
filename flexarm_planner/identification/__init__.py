"""Identification of an arm's springs from a measured response (``flexarm identify``).

:mod:`.excitation` designs the motion that excites every mode, :mod:`.recording` holds what
the arm's sensors measured during it, :mod:`.fit` fits the stiffness of each spring (and a tip
payload and damping ratios) to the recording.  Pure: no ROS imports.
"""
