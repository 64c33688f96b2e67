"""The one package that talks to rerun: every run's signals as a recording for timeline review.

rerun-sdk's API moves between versions (``pyproject.toml`` pins the range this module is
written and tested against), so nothing else in the rig imports it; ``rerun`` is imported on
first use, not at start-up (it costs about 0.3 s here, 10 s in the micro-VM).

Entity paths (stable; docs/recording.md, "Entity paths", lists them all):

    world/...            the top view: runway (edges, centre line, the two surfaces coloured by
                         adhesion), aircraft (outline and wheels, posed per period), trail, and
                         the MPC's prediction; x along the runway, +y left (drawn up)
    plant/state/*        true states;  plant/tyres/{nose,left,right}/*  forces, slips, loads;
    plant/wheels/*       wheel speeds; plant/actuators/*  rudder and brakes as they are;
    plant/inputs/*       the commands as they reached the plant; plant/gear/*  each gear's
                         position and its margin to the nearer runway edge; plant/phase
    controller/...       command/*, estimate/*, solve/* (time, status), events (text log:
                         fallbacks, safe-state entries and their reason), plan/* (input plan)
    ecu/*                commanded and applied torques, anti-skid activity, fault
    bus/MESSAGE/Signal   every decoded signal;  bus/frames  the raw frames (text log);
    bus/rejected         rejected frames with their reason (warnings);
    bus/timing/*         per-message period and the sensor-to-command latency

Timelines: ``sim_time`` always; ``wall_time`` in real-time runs; ``period`` (the control period
count) where a row belongs to one. Everything is buffered by the caller and sent in columns
(``rr.send_columns``, well under a microsecond a value, against about 80 us per ``rr.log``).
"""
