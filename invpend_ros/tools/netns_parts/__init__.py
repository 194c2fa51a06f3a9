"""The two-host split of ``netns``: the delayed link between namespaces, its relay, the sweeps."""
