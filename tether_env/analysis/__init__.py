"""Analysis as plain functions on the physics core: equilibria (:mod:`.equilibrium`), linearisation
(:mod:`.linearize`), modes and controllability (:mod:`.modes`), the LQR design and closed-loop runs
(:mod:`.lqr`) and the calibration of ``r_cp`` and ``I_p`` (:mod:`.calibration`)."""
