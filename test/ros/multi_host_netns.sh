#!/usr/bin/env bash
# The graph of launch/multi_host.launch on three "hosts" made of network namespaces of this
# machine, joined by veths on a bridge inside the first: A (10.231.0.1) runs roscore,
# triangulation_host.launch and a frame publisher (main.bag of test/ros/prepare.sh, raw and JPEG
# images + camera_info of cam1..cam4); B (.2) and C (.3) run pair_host.launch for cam1-cam3 and
# cam2-cam4 on the compressed images. Every process has ROS_MASTER_URI=http://10.231.0.1:11311 and
# ROS_IP of its namespace. multi_host_check.py asserts 4-view skeletons while both pair hosts
# run, then kills everything in C and asserts 2-view skeletons go on; it prints the skeleton
# rates. Nothing outside the namespaces it creates is configured; they are deleted on exit.
# Exits 77 (ctest SKIP_RETURN_CODE) where namespaces cannot be made.
# usage: multi_host_netns.sh [BUILD_DIR]   (data: $TRANSFUSION_POSE_TEST_DATA or BUILD/test_data;
#        MULTI_HOST_NETNS_KEEP=1 keeps the logs of every process)
set -eo pipefail  # no -u: catkin's setup.bash reads unset variables
export PATH="/usr/bin:/bin:/usr/sbin:/sbin:$PATH"
REPO="$(cd "$(dirname "$0")/../.." && pwd)"
BUILD="$(cd "${1:-$REPO/build}" && pwd)"
DATA="${TRANSFUSION_POSE_TEST_DATA:-$BUILD/test_data}"
RATE=2.5         # Hz: both pair hosts keep up on 2 cores with the 192-px model (at main.bag's 5 Hz only
                 # the 128-px one did; with the 192-px one 18 of 52 skeletons had all 4 views)
SKIP=77
log() { echo "multi_host_netns: $*"; }
skip() {
  log "SKIP: $*"
  exit $SKIP
}

source "$BUILD/devel/setup.bash"
for f in rig.yaml model.pt main.bag; do
  if [ ! -f "$DATA/$f" ]; then
    log "FAILED: $DATA/$f missing (run test/ros/prepare.sh $DATA)"
    exit 1
  fi
done

# multi_host.launch itself needs ssh to other hosts; check what it would start where.
/usr/bin/python3 - "$REPO/launch/multi_host.launch" <<'EOF'
import sys
import roslaunch.config
args = ["master_address:=10.0.0.1", "pair_host_1:=10.0.0.2", "pair_host_2:=10.0.0.3",
        "threads:=1"]
config = roslaunch.config.load_config_default([(sys.argv[1], args)], None, verbose=False)
where = {n.name: (n.machine_name, dict(n.env_args).get("ROS_HOSTNAME")) for n in config.nodes}
expected = {"transfusion_pose_manager": ("triangulation_host", "10.0.0.1"),
            "triangulation": ("triangulation_host", "10.0.0.1"),
            "rig_tf_publisher": ("triangulation_host", "10.0.0.1"),
            "pair_fusion_1_manager": ("pair_host_1", "10.0.0.2"),
            "pair_fusion_1": ("pair_host_1", "10.0.0.2"),
            "pair_fusion_2_manager": ("pair_host_2", "10.0.0.3"),
            "pair_fusion_2": ("pair_host_2", "10.0.0.3")}
assert where == expected, where
params = {k: p.value for k, p in config.params.items()}
assert params["/pair_fusion_1/pairs"] == [["cam1", "cam3"]], params["/pair_fusion_1/pairs"]
assert params["/pair_fusion_2/pairs"] == [["cam2", "cam4"]], params["/pair_fusion_2/pairs"]
assert params["/pair_fusion_1/image_transport"] == "compressed"
assert params["/pair_fusion_2/threads"] == 1  # arguments pass through to every host
assert config.machines["pair_host_1"].env_loader.endswith("scripts/env_loader.sh")
print("multi_host_netns: ok: multi_host.launch puts", sorted(where), "on their machines")
EOF

if [ "$(id -u)" != 0 ]; then skip "network namespaces need root"; fi
if ! command -v ip >/dev/null; then skip "no ip (iproute2)"; fi

TAG="tpmh$$"
NS_A="${TAG}a" NS_B="${TAG}b" NS_C="${TAG}c"
IP_A=10.231.0.1 IP_B=10.231.0.2 IP_C=10.231.0.3
MASTER="http://$IP_A:11311"
WORK="$(mktemp -d /tmp/multi_host_netns.XXXXXX)"
created=()

cleanup() {
  local status=$?
  trap - EXIT INT TERM
  # Only processes inside the namespaces made here: all of them were started by this script.
  for ns in "${created[@]}"; do
    ip netns pids "$ns" 2>/dev/null | xargs -r kill -TERM 2>/dev/null || true
  done
  for _ in $(seq 50); do
    alive=0
    for ns in "${created[@]}"; do
      if [ -n "$(ip netns pids "$ns" 2>/dev/null)" ]; then alive=1; fi
    done
    [ $alive = 0 ] && break
    sleep 0.1
  done
  for ns in "${created[@]}"; do
    ip netns pids "$ns" 2>/dev/null | xargs -r kill -KILL 2>/dev/null || true
    ip netns del "$ns" 2>/dev/null || true  # its veth ends (and the bridge) go with it
  done
  wait 2>/dev/null || true
  if [ $status -ne 0 ] && [ $status -ne $SKIP ]; then
    for f in "$WORK"/*.log; do
      [ -f "$f" ] || continue
      echo "----- $(basename "$f") (last 40 lines)"
      tail -n 40 "$f"
    done
  fi
  if [ -n "$MULTI_HOST_NETNS_KEEP" ]; then
    log "logs kept in $WORK"
  else
    rm -rf "$WORK"
  fi
  exit $status
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# Namespaces left by a run that was killed outright (no EXIT trap): its pid is gone.
for ns in $(ip netns list 2>/dev/null | sed -n 's/^\(tpmh[0-9]*[abc]\)\b.*/\1/p'); do
  owner="${ns#tpmh}"
  owner="${owner%?}"
  if ! kill -0 "$owner" 2>/dev/null; then
    ip netns pids "$ns" | xargs -r kill -KILL 2>/dev/null || true
    ip netns del "$ns" 2>/dev/null || true
  fi
done

if ! ip netns add "$NS_A" 2>"$WORK/netns.err"; then
  skip "cannot create a network namespace: $(cat "$WORK/netns.err")"
fi
created+=("$NS_A")
ip netns add "$NS_B" && created+=("$NS_B")
ip netns add "$NS_C" && created+=("$NS_C")
for ns in "$NS_A" "$NS_B" "$NS_C"; do ip -n "$ns" link set lo up; done
if ! ip -n "$NS_A" link add br0 type bridge 2>"$WORK/netns.err"; then
  skip "cannot create a bridge: $(cat "$WORK/netns.err")"
fi
ip -n "$NS_A" addr add "$IP_A/24" dev br0
ip -n "$NS_A" link set br0 up
for host in B C; do
  ns="${TAG}${host,,}"
  ip_var="IP_$host"
  # Both ends are created inside the namespaces: nothing appears in the host's namespace.
  if ! ip link add veth0 netns "$ns" type veth peer name "port$host" netns "$NS_A" \
    2>"$WORK/netns.err"; then
    skip "cannot create a veth pair: $(cat "$WORK/netns.err")"
  fi
  ip -n "$NS_A" link set "port$host" master br0 up
  ip -n "$ns" addr add "${!ip_var}/24" dev veth0
  ip -n "$ns" link set veth0 up
done
log "namespaces $NS_A ($IP_A), $NS_B ($IP_B), $NS_C ($IP_C) on a bridge in $NS_A"

# Runs "$@" in namespace $1 as a host of address $2 would, output to $WORK/$3.log.
on_host() {
  local ns="$1" address="$2" name="$3"
  shift 3
  ip netns exec "$ns" env -u ROS_HOSTNAME ROS_MASTER_URI="$MASTER" ROS_IP="$address" \
    ROS_HOME="$WORK/ros_home_$name" "$@" >"$WORK/$name.log" 2>&1 &
  disown  # killed with its namespace, on purpose: no job notice
}

# The env-loader of multi_host.launch finds a pair host's address from the route to the master.
found="$(ip netns exec "$NS_B" env -u ROS_IP -u ROS_HOSTNAME ROS_MASTER_URI="$MASTER" \
  "$REPO/scripts/env_loader.sh" printenv ROS_IP)"
if [ "$found" != "$IP_B" ]; then
  log "FAILED: env_loader.sh set ROS_IP=$found in $NS_B, not $IP_B"
  exit 1
fi
log "ok: env_loader.sh sets ROS_IP=$found on the pair host"

on_host "$NS_A" "$IP_A" roscore roscore -p 11311
for host in B C; do
  ns="${TAG}${host,,}"
  if ! ip netns exec "$ns" env ROS_MASTER_URI="$MASTER" timeout 20 /usr/bin/python3 -c "
import time, rosgraph
for _ in range(150):
    if rosgraph.is_master_online(): break
    time.sleep(0.1)
else: raise SystemExit(1)"; then
    log "FAILED: the master at $MASTER is not reachable from $ns"
    exit 1
  fi
done
log "ok: the master in $NS_A answers from $NS_B and $NS_C"

common=(rig:="$DATA/rig.yaml" bond:=--no-bond output:=screen)
# The hosts' keypoints of one instant arrive up to ~0.25 s apart on this loaded 2-core machine
# (printed as keypoints_arrival_spread): wait for them longer than the 0.15 s default.
on_host "$NS_A" "$IP_A" triangulation roslaunch --wait transfusion_pose triangulation_host.launch \
  "${common[@]}" max_wait:=0.5
on_host "$NS_B" "$IP_B" pair_host_b roslaunch --wait transfusion_pose pair_host.launch \
  "${common[@]}" name:=pair_fusion_b pairs:="[[cam1, cam3]]" model:="$DATA/model.pt" threads:=1
on_host "$NS_C" "$IP_C" pair_host_c roslaunch --wait transfusion_pose pair_host.launch \
  "${common[@]}" name:=pair_fusion_c pairs:="[[cam2, cam4]]" model:="$DATA/model.pt" threads:=1
on_host "$NS_A" "$IP_A" frame_publisher /usr/bin/python3 "$REPO/test/ros/frame_publisher.py" \
  --bag "$DATA/main.bag" --rig "$DATA/rig.yaml" --rate $RATE --quality 95 --duration 170

# In the foreground, its output in the test log; bounded like everything else.
ip netns exec "$NS_A" env -u ROS_HOSTNAME ROS_MASTER_URI="$MASTER" ROS_IP="$IP_A" \
  ROS_HOME="$WORK/ros_home_check" timeout 150 /usr/bin/python3 \
  "$REPO/test/ros/multi_host_check.py" --rig "$DATA/rig.yaml" --rate $RATE \
  --kill-netns "$NS_C" --kill-cameras cam2 cam4 --rx-netns "$NS_B" --rx-interface veth0 \
  --rx-cameras 2
log "PASSED"
