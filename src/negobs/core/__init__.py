"""What every install needs: errors and exit codes, atomic files, the typed params, image
decoding."""
