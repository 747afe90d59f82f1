"""The ff-gym command: its assembly, the options its subcommands share, one module per
group of subcommands. The only code of `baselines` that reads argparse."""
