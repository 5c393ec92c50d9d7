"""The fruit detector on pretrained features: its network, its targets and its fit (torch)."""
