"""The paper's method on one face set: wrenches, closure test, QPs, planner, certificates, epsilon."""
