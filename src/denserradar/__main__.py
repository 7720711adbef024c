from denserradar.cli import main

main()
