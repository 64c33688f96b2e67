"""A controller plugin for the aog-hil-rig, as a package of its own (docs/controllers.md)."""
