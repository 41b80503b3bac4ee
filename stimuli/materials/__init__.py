"""Materials: the BTF container, its directions, readers of measured data, synthetic BTFs."""
