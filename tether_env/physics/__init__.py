"""The physics core: parameters (:mod:`.params`), state layout and signs (:mod:`.state`), the thrust laws
(:mod:`.thrust`), the compiled equations of motion (:mod:`.core`), where a run stops (:mod:`.termination`) and
the Python wrappers, integrators and setters of the packed parameter vector (:mod:`.model`)."""
