"""The campaign's outputs: the summary, ``campaign.json``, ``cases.csv`` and ``success.png``."""
