"""Evaluation of forecasts: the paper's open-loop protocol and its metrics."""
