"""The paper's method on one face set, ROS-free: object model, wrench model, closure tests, QPs, planner.

Also the types every layer shares: options (:mod:`.options`), outcomes (:mod:`.outcomes`), results
(:mod:`.result`) and exceptions (:mod:`.exceptions`).
"""
