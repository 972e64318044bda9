from sdagger_cli.cli import main

main()
