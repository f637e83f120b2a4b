"""The competition bridge (issue: a MAVLink backend, a loopback simulator, a real-time
runner). So far: the wire formats the competition simulator uses besides MAVLink's own
messages (``codecs``: the race-status packet, camera chunks and their reassembly)."""
