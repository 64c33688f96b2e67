"""``hil test``: requirement-based test specs (hil.config.spec) run on the rig, judged, and
reported as verdicts.json, JUnit XML and a report (docs/acceptance.md)."""
