"""The physics core: parameters (:mod:`.params`), state layout and signs (:mod:`.state`), the compiled
equations of motion (:mod:`.core`) and their Python wrappers and integrators (:mod:`.model`)."""
