progress: true          # one progress line per evaluation interval on the console
