"""slamscope's command line, viewer and exports."""
