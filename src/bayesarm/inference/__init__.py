"""Engines: each turns a model, data and a prior into a :class:`~bayesarm.model.posterior.Posterior`
(regression, MLE, FSBM, Laplace at the mode, NUTS), with the draws' files and MCMC diagnostics."""
