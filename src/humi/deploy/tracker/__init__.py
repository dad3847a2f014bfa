"""Released whole-body trackers as the hierarchy's low level: TWIST2's policy, observation and
reference (:mod:`.twist2`), keypoint chunks to whole-body references (:mod:`.reference`) and
the controller the low-level node runs (:mod:`.controller`). ``twist2`` loads with the robot
profile (NumPy, onnxruntime); the reference and the controller need the IK (``humi[capture]``).
"""
