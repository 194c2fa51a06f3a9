"""What a person sees: the monitor's view, RViz markers, the Foxglove live view and its layout."""
