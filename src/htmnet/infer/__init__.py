"""Using a trained network: the completer API, frame files, camera streams, video and export."""
