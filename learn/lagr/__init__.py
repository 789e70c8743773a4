"""LAGR's learners (paper B): the example-based learner and its gradient-boosted variant."""
