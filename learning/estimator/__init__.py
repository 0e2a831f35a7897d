"""The learned object estimator of the ``estimated`` controller: a recurrent regressor from one robot's own
observation history to the :class:`~controllers.oracle.GraspDescription` its plan reads (:mod:`.model`), trained
DAgger-style on the controller's own rollouts (:mod:`.train`), and the controller that loads it (:mod:`.controller`).

Why a regressor of its own rather than the stage-2 encoder of a descriptor-mode DeReCo student
(``checkpoints/procedural/dereco_seed0/stage2.pt``, read out as :mod:`learning.diagnostics.descriptor_estimate`
does): that encoder learned the object from the histories the student's own actions produce, and what a robot
senses of an object depends on how it moves (where it descends, whether it closes on air, when it regrasps). Under
the scripted plan's approach its inputs are histories it never met. An estimator trained on the rollouts of the
controller it serves, labelled with the truth and refitted as the controller's behaviour changes with it, meets
at run time the histories it was trained on (Ross, Gordon and Bagnell 2011). It also reads out exactly what the
plan needs (the load a robot carries and the pad tilts, which the descriptor only implies) instead of the
descriptor.
"""
