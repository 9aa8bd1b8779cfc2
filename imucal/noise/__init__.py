"""Noise characterisation: Allan deviation, IEEE-952 terms, Gauss-Markov fit, exports."""
