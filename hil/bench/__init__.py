"""The benchmark (hil bench): what is measured, the JSBSim baseline, and the one table."""
