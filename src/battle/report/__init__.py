"""Reports and plots built from run folders."""
