"""The run directory and every file a run leaves: the run log's events, the checkpoint,
the report and the metadata (``rundir``), the rerun recording and its replay, the
odometry log. A new run file goes here, read and written through ``rundir``."""
