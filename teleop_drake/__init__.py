"""teleop_drake: IDA-PBC bilateral teleoperation under time-varying delay, built on Drake.

Data flows one way: config -> diagram -> simulator -> logs -> metrics/plots.
"""

__version__ = "0.1.0"
