"""The SCHED_FIFO hog of the fault tests: gaitsync.reliability.hog (also what
gaitsync faultcheck injects), runnable by path."""
import sys

from gaitsync.reliability.hog import main

if __name__ == "__main__":
    sys.exit(main())
