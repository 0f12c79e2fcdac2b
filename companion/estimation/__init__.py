"""State estimation and fault-tolerant perception (SPEC §7, thesis ch6).

Owns the branch filters, the dynamic model branch, the weighted average voter
(:mod:`.voter`), fault detection and identification (:mod:`.detector`), the recovery
decisions (:mod:`.recovery`), their parameters (:mod:`.perception_config`) and the
perception pipeline that wires them.
"""
