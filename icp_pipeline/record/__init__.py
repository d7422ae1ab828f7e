"""Recorders handed to the episode runner (MCAP, rerun), the MCAP reader and the replay."""

from icp_pipeline.record.mcap_log import McapLogError, McapRecorder, mcap_content_hash, read_mcap
from icp_pipeline.record.rerun_log import RerunRecorder, replay

__all__ = [
    "McapLogError",
    "McapRecorder",
    "RerunRecorder",
    "mcap_content_hash",
    "read_mcap",
    "replay",
]
