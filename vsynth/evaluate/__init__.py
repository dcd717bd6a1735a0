"""Evaluation: objective measures, leave-one-out runs, plots, and the Turing test."""
