"""Experiment (not used by `Loader`): the two lift cylinders as real bodies - a barrel on a pin of
the front frame, a rod on a prismatic joint, the rod's end closed onto the boom with a
JOINT_POINT2POINT constraint - driven by force-limited prismatic velocity motors, as in the paper.

`python -m vehicle.closed_loop_experiment [solver_iterations]` raises the boom for 8 s at the
data-sheet cylinder speed (0.116 m/s, full force 2 x 825 kN) and prints the boom angle, stroke,
cylinder force, loop-closure error and steps/s. Measured on the project machine (docs/vehicle.md):
the loop holds (< 1 mm) but PyBullet's multibody solver transmits the motor force through the
loop only with hundreds of iterations: 20 it. -> 0.3 deg of boom travel, 100 it. -> 0.6 deg,
400 it. -> 32 deg in 8.5 s (the data sheet: 60 deg in 7.5 s) at ~380 steps/s. This is why
`Loader` applies the cylinders through their pin kinematics on the revolute joints instead.
"""
import math, os, sys, tempfile, time

import numpy as np
import pybullet as p
from vehicle.config import load_vehicle_config
from vehicle import model


def main():
    _URDF = os.path.join(tempfile.mkdtemp(prefix="lhd_loop_"), "loop.urdf")
    iters=int(sys.argv[1]) if len(sys.argv)>1 else 20
    cfg=load_vehicle_config(overrides={"solver_iterations":iters, "start_boom_deg":0.0})
    urdf, lay = model.build_urdf(cfg)
    ch=cfg.chassis; h=cfg.hydraulics
    P=np.array([ch.boom_pivot[0],0,ch.boom_pivot[1]]); waist=np.array([0,0,ch.waist_height])
    A=P+np.array([h.lift_frame_pin[0],0,h.lift_frame_pin[1]]); B=P+np.array([h.lift_boom_pin[0],0,h.lift_boom_pin[1]])
    d=B-A; L0=np.linalg.norm(d); pitch=math.atan2(-d[2],d[0])
    links=""; joints=""
    for s,name in ((1,"l"),(-1,"r")):
        y=0.9*s
        links+=f'<link name="lift_barrel_{name}"><inertial><origin xyz="0.6 0 0"/><mass value="300"/><inertia ixx="5" iyy="40" izz="40" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        links+=f'<link name="lift_rod_{name}"><inertial><origin xyz="{L0-0.6} 0 0"/><mass value="200"/><inertia ixx="3" iyy="25" izz="25" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        o=A-waist
        joints+=f'<joint name="lift_barrel_pin_{name}" type="continuous"><parent link="front_frame"/><child link="lift_barrel_{name}"/><origin xyz="{o[0]} {y} {o[2]}" rpy="0 {pitch} 0"/><axis xyz="0 1 0"/></joint>'
        joints+=f'<joint name="lift_cyl_{name}" type="prismatic"><parent link="lift_barrel_{name}"/><child link="lift_rod_{name}"/><origin xyz="0 0 0"/><axis xyz="1 0 0"/><limit lower="0" upper="{3.083-L0}" effort="1e9" velocity="1"/></joint>'
    urdf=urdf.replace("</robot>", links+joints+"</robot>")
    open(_URDF,"w").write(urdf)
    from pybullet_utils import bullet_client
    bc=bullet_client.BulletClient(p.DIRECT)
    bc.setGravity(0,0,-9.81); bc.setPhysicsEngineParameter(fixedTimeStep=1/64, numSolverIterations=iters)
    pl=bc.createMultiBody(0, bc.createCollisionShape(bc.GEOM_PLANE)); bc.changeDynamics(pl,-1,lateralFriction=0.8)
    body=bc.loadURDF(_URDF,[0,0,ch.waist_height-0.05],flags=bc.URDF_USE_INERTIA_FROM_FILE)
    names={bc.getJointInfo(body,j)[12].decode():j for j in range(bc.getNumJoints(body))}
    nj=bc.getNumJoints(body)
    bc.setJointMotorControlArray(body, list(range(nj)), bc.VELOCITY_CONTROL, targetVelocities=[0]*nj, forces=[0]*nj)
    # lock other hydraulics (bucket, waist) with strong motors, tyre joints stiff
    for n in ("bucket","front_frame"):
        bc.setJointMotorControl2(body, names[n], bc.VELOCITY_CONTROL, targetVelocity=0, force=1e7)
    for j in range(nj): bc.changeDynamics(body, j, jointLimitForce=1e9)
    for n in names:
        if "hub" in n: bc.setJointMotorControl2(body, names[n], bc.POSITION_CONTROL, targetPosition=0.05, force=1e7)
    # closing constraints: rod tip (L0 along rod x) to boom pin B (in boom frame: B-P)
    cids=[]
    for s,name in ((1,"l"),(-1,"r")):
        def to_com(link, pt):
            di=bc.getDynamicsInfo(body, link); ip, io = np.array(di[3]), di[4]
            R=np.array(p.getMatrixFromQuaternion(io)).reshape(3,3)
            return list(R.T@(np.array(pt)-ip))
        c=bc.createConstraint(body, names[f"lift_rod_{name}"], body, names["boom"], bc.JOINT_POINT2POINT, [0,0,0], to_com(names[f"lift_rod_{name}"],[L0,0,0]), to_com(names["boom"],[B[0]-P[0], 0.9*s, B[2]-P[2]]))
        bc.changeConstraint(c, maxForce=1e10); cids.append(c)
    F=cfg.hydraulics.lift.area*cfg.hydraulics.relief_pressure
    def err():
        e=[]
        for s,name in ((1,"l"),(-1,"r")):
            r=bc.getLinkState(body,names[f"lift_rod_{name}"],computeForwardKinematics=1)
            tip=np.array(r[4])+np.array(p.getMatrixFromQuaternion(r[5])).reshape(3,3)@np.array([L0,0,0])
            b=bc.getLinkState(body,names["boom"],computeForwardKinematics=1)
            pin=np.array(b[4])+np.array(p.getMatrixFromQuaternion(b[5])).reshape(3,3)@np.array([B[0]-P[0],0.9*s,B[2]-P[2]])
            e.append(np.linalg.norm(tip-pin))
        return max(e)
    t0=time.perf_counter(); emax=0
    for k in range(64*9):
        v=0.116 if k<64*8 else 0.0
        bc.setJointMotorControlArray(body,[names["lift_rod_l"],names["lift_rod_r"]], bc.VELOCITY_CONTROL, targetVelocities=[v,v], forces=[F,F])
        bc.stepSimulation()
        if k%32==0:
            e=err(); emax=max(emax,e)
            print(k, "boom deg", round(math.degrees(bc.getJointState(body,names["boom"])[0]),2), "stroke", round(bc.getJointState(body,names["lift_rod_l"])[0],3), "F kN", round(bc.getJointState(body,names["lift_rod_l"])[3]/1e3), "loop err mm", round(1e3*e,2))
    print("steps/s", 64*9/(time.perf_counter()-t0), "max loop err mm", 1e3*emax)


if __name__ == "__main__":
    main()
