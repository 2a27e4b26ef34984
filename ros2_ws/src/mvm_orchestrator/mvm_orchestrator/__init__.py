"""
Matrix-vector-product orchestrator node (mvm_orchestrator).

Turns a target matrix into per-section targets, drives the loops to
lock, runs matrix-vector products and records every topic to MCAP.
"""
