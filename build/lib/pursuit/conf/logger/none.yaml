# No tracker: metrics go to the progress bar only.
backend: none
