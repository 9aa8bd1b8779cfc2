"""Reading and writing of IMU logs and imucal's YAML files."""
