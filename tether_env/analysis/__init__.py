"""Analysis as plain functions on the physics core: equilibria (:mod:`.equilibrium`), linearisation
(:mod:`.linearize`), modes and controllability (:mod:`.modes`), the LQR design and closed-loop runs
(:mod:`.lqr`), the task's time scales (:mod:`.timing`: the recovery time and the orbital period) and the
calibration of ``r_cp`` and ``I_p`` (:mod:`.calibration`)."""
