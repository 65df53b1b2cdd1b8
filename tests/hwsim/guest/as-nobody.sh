#!/bin/sh
# hwsim-as-nobody CMD...: runs CMD as uid/gid 65534 without any capability (busybox's setpriv
# cannot change uid, su can). Arguments must not need quoting (plan steps never do).
exec su -s /bin/sh nobody -c "exec $*"
