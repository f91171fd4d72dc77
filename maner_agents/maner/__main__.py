"""``python -m maner_agents.maner NET DATA_DIR OUT_DIR``: train one heatmap network."""

from .training import main

main()
