"""Building blocks shared by the algorithms and the influence estimators."""
