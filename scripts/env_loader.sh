#!/usr/bin/env bash
# env-loader of the pair hosts in launch/multi_host.launch (roslaunch runs it over ssh with the
# remote roslaunch as arguments): sets up the catkin workspace this script lives in (else
# /opt/ros/*), sets ROS_IP to this host's address on the route to the master unless ROS_IP or
# ROS_HOSTNAME is set (the other hosts must reach this host's nodes by it), then runs "$@".
dir="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
setup=""
while [ "$dir" != "/" ] && [ -z "$setup" ]; do
  for candidate in "$dir/devel/setup.bash" "$dir/build/devel/setup.bash" "$dir/setup.bash"; do
    if [ -f "$candidate" ]; then
      setup="$candidate"
      break
    fi
  done
  dir="$(dirname "$dir")"
done
if [ -z "$setup" ]; then
  for candidate in /opt/ros/*/setup.bash; do
    [ -f "$candidate" ] && setup="$candidate"
  done
fi
if [ -n "$setup" ]; then
  # shellcheck disable=SC1090
  source "$setup"
else
  echo "env_loader.sh: no catkin setup.bash found, using the environment as it is" >&2
fi
if [ -z "$ROS_IP" ] && [ -z "$ROS_HOSTNAME" ] && [ -n "$ROS_MASTER_URI" ]; then
  master="${ROS_MASTER_URI#*://}"
  master="${master%%[:/]*}"
  master_ip="$(getent ahostsv4 "$master" | awk 'NR == 1 { print $1 }')"
  if [ -n "$master_ip" ]; then
    ROS_IP="$(ip -4 route get "$master_ip" 2>/dev/null | sed -n 's/.* src \([0-9.]*\).*/\1/p')"
    [ -n "$ROS_IP" ] && export ROS_IP
  fi
fi
exec "$@"
