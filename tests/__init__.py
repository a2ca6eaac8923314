"""The test suite (a package, so that its modules share helpers).

pymavlink's mavutil picks MAVLink 1 or 2 once, when it is first imported, from ``$MAVLINK20``
(which ``gcs_planner.link`` sets), but mavwp's loader asks the variable again on every line:
a test module that imported mavutil before anything imported ``gcs_planner.link`` would then
build MAVLink 2 messages from MAVLink 1 classes. So it is set here, before any test module.
"""

import os

os.environ.setdefault("MAVLINK20", "1")
