"""The model layer: named parameter blocks (:mod:`.layout`), the log-likelihood
(:mod:`.likelihood`),
the kinds of measurement and their noise models, the :class:`~bayesarm.model.model.Model` every
engine takes, priors and the one result type (:class:`~bayesarm.model.posterior.Posterior`)."""
