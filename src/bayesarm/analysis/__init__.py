"""What a belief says: predictions with bounds (:mod:`.prediction`), how well a Gaussian matches
the exact posterior (:mod:`.agreement`), identifiability, and Bayesian design."""
