"""One function for each command's job, below the command line and above the domain: a
command parses its options into a request, calls the use case, prints what it returns
and exits. Use cases raise typed errors (``mission.common.errors``) and report progress
through the hooks they are given; they never print or pick exit codes. A new command's
job goes here."""
