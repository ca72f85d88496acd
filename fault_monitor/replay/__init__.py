"""`replay`: bags through the monitor's own pipeline, by concern.

options        ReplayOptions, the topic and joint maps, UsageError
outputs        which bags the arguments name; where the outputs go (./replay_out/ by default)
metadata       the bag's rosbag2 custom_data: the payload the controller was told
session        OfflineSession: bag messages -> MonitorPipeline.add, verdicts collected, output bag
inputs         StreamProfile: what each stream is (rate from stamps, joints, effort)
timeline       the label changes per joint; the timeline PNG
report         ReplayReport, its text, .report.json / .report.md
offline        replay_offline: one bag, its report and files
fleet          many bags as Ray tasks (or local processes); fleet_summary: per bag and per class
live           --live: publish the bag on ROS topics at the recorded rate
cli            the `replay` command
"""

from fault_monitor.replay.cli import main
from fault_monitor.replay.offline import replay_offline
from fault_monitor.replay.options import ReplayOptions, UsageError
from fault_monitor.replay.session import OfflineSession

__all__ = ["OfflineSession", "ReplayOptions", "UsageError", "main", "replay_offline"]
