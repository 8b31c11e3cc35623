"""Objectives and value estimators (TD-MPC2 loss, variance-penalised target; the TD-MPC2 milestone; empty so far)."""
