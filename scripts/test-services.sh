#!/usr/bin/env bash
# Start (or stop) the PostgreSQL and Redis that the tests use, on loopback, with their data under
# /tmp so that nothing of the machine's own services is touched.  Usage: test-services.sh start|stop
set -euo pipefail
PG_PORT=${DEXPREFS_TEST_PG_PORT:-55432}
REDIS_PORT=${DEXPREFS_TEST_REDIS_PORT:-56379}
BASE=${DEXPREFS_TEST_SERVICES_DIR:-/tmp/dexprefs-test-services}
PGDATA="$BASE/pg"
PGBIN=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1)

as_pg() {
  if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}

start() {
  mkdir -p "$BASE"
  [ "$(id -u)" = 0 ] && chown postgres "$BASE" 2>/dev/null || true
  if ! [ -s "$PGDATA/PG_VERSION" ]; then
    as_pg "$PGBIN/initdb" -D "$PGDATA" -U postgres -A trust --no-sync -E UTF8 >/dev/null
  fi
  if ! as_pg "$PGBIN/pg_ctl" -D "$PGDATA" status >/dev/null 2>&1; then
    as_pg "$PGBIN/pg_ctl" -D "$PGDATA" -l "$BASE/pg.log" -w -t 60 start \
      -o "-p $PG_PORT -k $BASE -c listen_addresses=127.0.0.1 -c max_connections=300 -c fsync=off" >/dev/null
  fi
  if ! redis-cli -h 127.0.0.1 -p "$REDIS_PORT" ping >/dev/null 2>&1; then
    redis-server --bind 127.0.0.1 --port "$REDIS_PORT" --daemonize yes --save "" --appendonly no \
      --dir "$BASE" --logfile "$BASE/redis.log" --pidfile "$BASE/redis.pid"
    for _ in $(seq 50); do redis-cli -h 127.0.0.1 -p "$REDIS_PORT" ping >/dev/null 2>&1 && break; sleep 0.1; done
  fi
  echo "postgresql on 127.0.0.1:$PG_PORT, redis on 127.0.0.1:$REDIS_PORT"
}

stop() {
  [ -s "$PGDATA/PG_VERSION" ] && as_pg "$PGBIN/pg_ctl" -D "$PGDATA" -m fast stop >/dev/null 2>&1 || true
  redis-cli -h 127.0.0.1 -p "$REDIS_PORT" shutdown nosave >/dev/null 2>&1 || true
}

"${1:-start}"
