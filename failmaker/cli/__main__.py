from failmaker.cli.main import main

main()
