"""The live view of a collection (`--live`): a Foxglove WebSocket server fed by the logs' tap."""
