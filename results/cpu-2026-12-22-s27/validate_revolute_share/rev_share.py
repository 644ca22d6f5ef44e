"""validate with the revolute share overridden: python rev_share.py SHARE -- <validate args>"""
import sys
import gxjax._src.sample as s
s.ANTIPODAL_SHARES = (s.ANTIPODAL_SHARES[0], float(sys.argv[1]), s.ANTIPODAL_SHARES[2])
from experiments.validate import main
main(sys.argv[3:])
