"""Flight logs: the ULog topics and their samplers, the .tlog writer."""
