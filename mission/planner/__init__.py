"""Route repair and routing by artificial potential fields (``planner``), and the
insertion of landmark checks for accuracy (``accuracy``)."""
