"""Training scripts: metric learning of descriptor heads on AWFT channels (``train.py``)."""
