"""Assisted reward design (thesis ch. 4): planner, belief, designers, acquisition, experiment."""
