"""Fault injection: a node's own sending spoiled as the scenario's [faults] asks, and a babbling node."""
