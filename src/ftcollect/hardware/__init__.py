"""Real hardware: the robots' and sensors' own protocols, and emulators that speak them."""
