"""The monitor's pipeline in stages (no ROS); `MonitorPipeline` composes them.

config     PipelineConfig: the settings, checked
decode     CDR JointState bytes -> rows, rejects counted
streams    StreamBuffer: per-stream ring buffers, validation, time bases, counters
features   FeatureStage: the residual front end over /joint_states
classify   ClassifierStage: complete windows -> one batched forward pass
tracker    Tracker: debounce, state, ambiguity, offset latch
monitor    MonitorPipeline: the route of one sample from bytes to verdicts
feed       offline: arrays -> CDR bytes -> MonitorPipeline (benches, sweeps, tests)
"""

from fault_monitor.pipeline.config import SAMPLE_PERIOD_NS, STREAMS, PipelineConfig
from fault_monitor.pipeline.monitor import MonitorPipeline, PipelineOutput

__all__ = ["SAMPLE_PERIOD_NS", "STREAMS", "MonitorPipeline", "PipelineConfig", "PipelineOutput"]
