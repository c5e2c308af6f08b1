# Sourced by the long-running scripts (study.sh, pmic_release_queue.sh) after they renice themselves.
# Under sched_autogroup (Linux's default on desktops and many VMs) niceness only ranks the processes of one
# session against each other, and each session gets an equal share of the CPU: a job started with setsid would
# compete with an interactive shell as an equal whatever its niceness. When the sourcing script leads its own
# session, lower that session's group as well (the file exists only where the kernel groups by session).
if [ -w /proc/self/autogroup ] && [ "$(ps -o sid= -p $$ | tr -d ' ')" = "$$" ]; then
    echo 10 > /proc/self/autogroup
fi
