//! The rigid bodies' states as CSV rows, one per body and frame (`bodies.csv` beside the frames).

use unisph::World;

/// The header of the body CSV.
pub const BODY_CSV_HEADER: &str = "frame,time,body,name,x,y,z,qx,qy,qz,qw,vx,vy,vz,wx,wy,wz\n";

/// One row per rigid body of `world` at frame `frame`: centre of mass (m), orientation (unit
/// quaternion, x y z w), velocity (m/s) and angular velocity (rad/s, world frame). Empty without
/// bodies.
pub fn body_csv_rows(world: &World, frame: u64) -> String {
    let Some(rigid) = world.stage::<unisph::rigid::RigidBodies>() else {
        return String::new();
    };
    let mut out = String::new();
    for (i, b) in rigid.bodies.iter().enumerate() {
        let (x, q, v, w) = (b.position, b.orientation, b.velocity, b.angular_velocity);
        // A scene's names are JSON paths ("objects[3]"): quoted, since they may hold commas.
        out.push_str(&format!(
            "{frame},{},{i},\"{}\",{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            world.time,
            b.name.replace('"', "'"),
            x.x,
            x.y,
            x.z,
            q.x,
            q.y,
            q.z,
            q.w,
            v.x,
            v.y,
            v.z,
            w.x,
            w.y,
            w.z
        ));
    }
    out
}
