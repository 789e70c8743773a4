"""The marble maze's learners (paper A): contact inference and segmentation, the memory, the
primitive agent, practice's Q values, and the DIRECT baseline."""
