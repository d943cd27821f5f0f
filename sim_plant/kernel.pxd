# The C types of sim_plant/kernel.py's locals, for its compiled twin (setup.py builds
# sim_plant._kernel_c from kernel.py and this file). The Python file is the kernel; this
# file only declares types. libc's math replaces the math module's exp, sqrt and tanh.
import cython
from libc cimport math

cdef double SERIES_BELOW

@cython.locals(dv=cython.double, dd=cython.double, dn=cython.double, x=cython.double,
               ax=cython.double, val=cython.double, slope=cython.double, e=cython.double,
               sl=cython.double)
cdef (double, double, double, double) track(double vt, double kv, double grip,
                                            double v_ref2, double inv_scale)

@cython.locals(rs=cython.double, inv_scale=cython.double, v_ref2=cython.double,
               kt_nw=cython.double, r_m=cython.double, visc_in=cython.double,
               worm=cython.double, inv_wc=cython.double, visc_out=cython.double,
               mass=cython.double, crr=cython.double, inv_vroll=cython.double,
               inv_g=cython.double, pivot=cython.double, check=cython.bint,
               a1=cython.double, a2=cython.double, a3=cython.double,
               i=cython.double, q=cython.double, q1=cython.double, q2=cython.double,
               q3=cython.double, v=cython.double, s=cython.double, shaft=cython.double,
               ang1=cython.double, ang2=cython.double, ang3=cython.double,
               lo=cython.double, hi=cython.double, ref=cython.double,
               travel=cython.double, mom1=cython.double, mom2=cython.double,
               refined=cython.int, hs=cython.double, hk=cython.double,
               inv_m00=cython.double, c_in=cython.double, d_out=cython.double,
               h_rs2=cython.double, h_worm=cython.double, mh_rs=cython.double,
               left=cython.int, trial=cython.bint, d=cython.double,
               k1=cython.double, k2=cython.double, k3=cython.double,
               n1=cython.double, n2=cython.double, n3=cython.double, w0=cython.double,
               f1=cython.double, sl1=cython.double, ts1=cython.double, dn1=cython.double,
               f2=cython.double, sl2=cython.double, ts2=cython.double, dn2=cython.double,
               f3=cython.double, sl3=cython.double, ts3=cython.double, dn3=cython.double,
               y=cython.double, th_v=cython.double, th_w=cython.double,
               rolling=cython.double, b0=cython.double, tau0=cython.double,
               c0=cython.double, bv=cython.double, mvv=cython.double,
               qq=cython.double, rq=cython.double, qv=cython.double, vq=cython.double,
               det=cython.double, dq=cython.double, dv_=cython.double,
               dq1=cython.double, dq2=cython.double, dq3=cython.double,
               d1=cython.double, d2=cython.double, d3=cython.double,
               rq1=cython.double, rq2=cython.double, rq3=cython.double,
               cv1=cython.double, cv2=cython.double, cv3=cython.double,
               vq1=cython.double, vq2=cython.double, vq3=cython.double,
               u1=cython.double, u2=cython.double, u3=cython.double, sm=cython.double,
               p1=cython.double, p2=cython.double, p3=cython.double,
               t1=cython.double, t2=cython.double, t3=cython.double,
               e1=cython.double, e2=cython.double, e3=cython.double, ds=cython.double,
               turn=cython.double, b=tuple, m=tuple)
cpdef tuple integrate(tuple consts, tuple coarse, tuple fine, int refine, double lim,
                      bint locked, tuple a, tuple x, double voltage_v, int n, object cell)
