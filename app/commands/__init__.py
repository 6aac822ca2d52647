"""The `slamscope` subcommands, one module each: `add_parser(sub)` builds its parser, `run(args)` runs it."""

from app.commands import (
    app,
    correct,
    dataset,
    demo,
    evaluate,
    experiment,
    export_map,
    export_rerun,
    fetch_weights,
    run,
    score,
    search,
    simulate,
    sweep,
    to_bag,
)

# In the order `slamscope --help` lists them.
COMMANDS = (simulate, run, sweep, evaluate, demo, fetch_weights, to_bag, dataset, correct, experiment, search, export_rerun,
            export_map, app, score)
