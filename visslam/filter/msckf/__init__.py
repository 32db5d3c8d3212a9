"""The multi-state constraint Kalman filter: its maths (:mod:`.features`), its frame policy
(:mod:`.window`) and the variant component (:mod:`.variant`, registered as ``msckf``)."""
